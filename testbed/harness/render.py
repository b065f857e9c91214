"""Headless video of runs: OSMesa by default, EGL where available.

A run is rendered by replaying its logged states into a MuJoCo model used as a puppet (set the
state, ``mj_forward``, render), so a run on the analytic twin can be watched exactly like one
on the MuJoCo plant. Frames are rendered at the video's rate, not every physics step, and
streamed to imageio-ffmpeg one by one (never buffered whole).

Quadrotor videos show the gates, the reference path (green), the flown trail (blue), the cable
and payload, with a chase camera (or a fixed overview) and a small overlay with time, speed and
position error; a run with wind (``wind_x, wind_y, wind_z`` logged) also shows the wind the plant
felt as an orange arrow above the vehicle (0.25 m per m/s, pointing downwind) and its speed.
"""

from __future__ import annotations

import functools
import importlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.core import TestbedError
from testbed.harness.video import write_video

QUAD_CAMERAS = ("chase", "overview")
WING_CAMERAS = ("side", "three_quarter")
_GL_HINT = (
    "install the software renderer with `sudo apt-get install -y libosmesa6` (Debian/Ubuntu), "
    "or set MUJOCO_GL=egl on a machine with EGL"
)


@dataclass(frozen=True)
class VideoSpec:
    """Video options. ``width``/``height`` [px], ``fps`` [1/s]."""

    width: int = 640
    height: int = 480
    fps: int = 30
    camera: str = "chase"
    overlay: bool = True
    trail_seconds: float = 3.0

    def check(self, cameras: tuple[str, ...]) -> None:
        if self.camera not in cameras:
            raise TestbedError(f"unknown camera '{self.camera}'; this video offers {', '.join(cameras)}")
        if self.width < 16 or self.height < 16 or self.width % 16 or self.height % 16:
            raise TestbedError(
                f"video size {self.width}x{self.height}: width and height must be multiples "
                "of 16 px (e.g. 640x480, 1280x720) for the h264 encoder"
            )
        if not 1 <= self.fps <= 240:
            raise TestbedError(f"fps must be between 1 and 240, got {self.fps}")


def check_output_path(path: str | Path) -> Path:
    """Refuse a video path in a missing folder or an unwritable file, before any simulation."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise TestbedError(f"video path {path} must end in .mp4")
    if not path.parent.is_dir():
        raise TestbedError(
            f"folder {path.parent} does not exist: create it (mkdir -p {path.parent}) or choose another --out"
        )
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise TestbedError(f"cannot write {path}: {exc.strerror}; choose another --out") from None
    if not existed:
        path.unlink()
    return path


def gl_backend() -> str:
    """The GL backend testbed chose (testbed/__init__), loaded into mujoco's renderer at the first
    call: mujoco was imported with ``MUJOCO_GL=disable`` so that processes which never render do
    not load PyOpenGL (~0.6 s). -> its name ("osmesa", "egl", ...)."""
    from mujoco.rendering.classic import gl_context

    backend = os.environ.get("TESTBED_GL_BACKEND", os.environ.get("MUJOCO_GL", ""))
    if getattr(gl_context, "GLContext", None) is None and backend:  # imported with GL disabled
        os.environ["MUJOCO_GL"] = backend
        importlib.reload(gl_context)  # the module picks its backend from MUJOCO_GL as it runs
    return backend


def make_renderer(model, *, width: int, height: int):
    """A ``mujoco.Renderer``; a missing GL library is a clear error naming the package."""
    import mujoco

    backend = gl_backend()
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except (AttributeError, ImportError, OSError, RuntimeError) as exc:
        raise TestbedError(f"no OpenGL for headless rendering (MUJOCO_GL={backend}: {exc}); {_GL_HINT}") from None


# --- scene decorations ----------------------------------------------------------------------
def _add_polyline(scene, points: np.ndarray, rgba, width: float) -> None:
    """Line segments through ``points`` (n, 3) [m]; ``width`` in pixels."""
    points = np.asarray(points, dtype=float)
    if len(points) >= 2:
        _add_segments(scene, points[:-1], points[1:], rgba, width)


def _add_segments(scene, starts: np.ndarray, ends: np.ndarray, rgba, width: float) -> None:
    """Line segments ``starts[i]`` -> ``ends[i]`` (n, 3) [m]; ``width`` in pixels. Lines cost
    ~100x less than capsules in software GL, but each is still a draw call (~15 µs in llvmpipe),
    so degenerate segments and those wholly behind the scene's camera are skipped."""
    import mujoco

    eye, forward = np.array(scene.camera[0].pos), np.array(scene.camera[0].forward)
    ahead = np.maximum((starts - eye) @ forward, (ends - eye) @ forward) > 0.0
    keep = ahead & (np.linalg.norm(ends - starts, axis=1) > 1e-6)
    starts, ends = starts[keep], ends[keep]
    room = scene.maxgeom - scene.ngeom
    color = np.asarray(rgba, dtype=np.float32)
    zeros3, zeros9 = np.zeros(3), np.zeros(9)
    line = mujoco.mjtGeom.mjGEOM_LINE
    for a, b in zip(starts[:room], ends[:room]):
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, line, zeros3, zeros3, zeros9, color)
        mujoco.mjv_connector(g, line, width, a, b)
        scene.ngeom += 1


WIND_ARROW_SCALE = 0.25  # m of arrow per m/s of wind
WIND_ARROW_RGBA = (1.0, 0.55, 0.0, 1.0)


def _add_arrow(scene, start: np.ndarray, end: np.ndarray, rgba, width: float) -> None:
    """An arrow geom from ``start`` to ``end`` (3,) [m], shaft ``width`` [m]; nothing if degenerate."""
    import mujoco

    if scene.ngeom >= scene.maxgeom or np.linalg.norm(np.subtract(end, start)) < 1e-6:
        return
    g = scene.geoms[scene.ngeom]
    arrow = mujoco.mjtGeom.mjGEOM_ARROW
    mujoco.mjv_initGeom(g, arrow, np.zeros(3), np.zeros(3), np.zeros(9), np.asarray(rgba, dtype=np.float32))
    mujoco.mjv_connector(g, arrow, width, np.asarray(start, dtype=float), np.asarray(end, dtype=float))
    scene.ngeom += 1


def wind_arrow(position: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) [m] of the wind arrow: centred 0.5 m above ``position``, along ``wind`` [m/s]."""
    centre = np.asarray(position, dtype=float) + (0.0, 0.0, 0.5)
    half = 0.5 * WIND_ARROW_SCALE * np.asarray(wind, dtype=float)
    return centre - half, centre + half


@functools.lru_cache(maxsize=8)
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """White ``lines`` on a translucent black box in the top-left corner of ``frame`` (h, w, 3),
    drawn in place. Only the box's pixels go through PIL (the whole frame cost ~4 ms)."""
    from PIL import Image, ImageDraw

    font = _font(max(12, frame.shape[0] // 32))
    pad, x0, y0 = 6, 4, 4
    boxes = [font.getbbox(line) for line in lines]
    w = min(max(b[2] for b in boxes) + 2 * pad, frame.shape[1] - x0)
    h = min(sum(b[3] - b[1] + 4 for b in boxes) + 2 * pad, frame.shape[0] - y0)
    region = frame[y0 : y0 + h, x0 : x0 + w]
    img = Image.fromarray(region)
    draw = ImageDraw.Draw(img, "RGBA")
    draw.rectangle([0, 0, w, h], fill=(0, 0, 0, 140))
    y = pad
    for line, box in zip(lines, boxes):
        draw.text((pad, y), line, fill=(255, 255, 255, 255), font=font)
        y += box[3] - box[1] + 4
    frame = frame if frame.flags.writeable else frame.copy()
    frame[y0 : y0 + h, x0 : x0 + w] = np.asarray(img)
    return frame


def frame_times(duration: float, fps: int) -> np.ndarray:
    """Video frame times [s]: ``round(duration * fps)`` frames at 1/fps."""
    return np.arange(int(round(duration * fps))) / fps


class _PuppetFrames:
    """Frames of a logged run replayed into a MuJoCo puppet: one frame per video time, the
    logged sample nearest to it. Subclasses build the puppet in ``open`` and draw in ``draw``."""

    def __init__(self, result, spec: VideoSpec) -> None:
        self.result, self.spec = result, spec
        t_log = result.series["time"]
        self.duration = float(t_log[-1]) if len(t_log) else 0.0  # [s]
        self.dt_log = float(t_log[1] - t_log[0]) if len(t_log) > 1 else 1.0  # [s]
        self.times = frame_times(self.duration, spec.fps)
        self.n_frames = len(self.times)
        self.k = np.minimum(np.round(self.times / self.dt_log).astype(int), max(len(t_log) - 1, 0))
        self._puppet = self._renderer = None

    def _open_puppet(self, puppet) -> None:
        self._puppet = puppet
        self._renderer = make_renderer(puppet.model, width=self.spec.width, height=self.spec.height)

    def _finish(self, i: int, lines: list[str]) -> np.ndarray:
        """Render the scene built for frame ``i`` and add the overlay (time, run, ``lines``)."""
        frame = self._renderer.render()
        if not self.spec.overlay:
            return frame
        head = f"t = {self.times[i]:5.2f} s   {self.result.controller} / {self.result.plant}"
        return _overlay(frame, [head, *lines])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        if self._puppet is not None:
            self._puppet.close()
        self._puppet = self._renderer = None


# --- quadrotor ------------------------------------------------------------------------------
class QuadrotorFrames(_PuppetFrames):
    """The frames of a quadrotor RunResult (either plant), drawn with the MuJoCo model as a
    puppet. Picklable until ``open()``, so segments can be drawn in worker processes."""

    def __init__(self, result, scenario, spec: VideoSpec, reference=None) -> None:
        super().__init__(result, spec)
        self.scenario = scenario
        self.reference = reference if reference is not None else scenario.reference()
        states = result.series["state"]
        dur = self.duration
        ref_t = np.linspace(0.0, min(getattr(self.reference, "duration", dur), max(dur, 1e-3)), 150)
        self.ref_path = np.array([self.reference.sample(float(t)).position for t in ref_t])
        self.grid = _floor_grid(np.vstack([self.ref_path, states[:, 0:3]]))
        self.headings = _chase_headings(states[self.k, 3:5]) if spec.camera == "chase" else None
        self.trail_stride = max(1, int(round(0.05 / self.dt_log)))  # a trail point every 50 ms
        self.trail_samples = int(spec.trail_seconds / self.dt_log)
        series = result.series
        self.wind = (
            np.column_stack([series["wind_x"], series["wind_y"], series["wind_z"]]) if "wind_x" in series else None
        )  # (n, 3) [m/s] the wind the plant felt, or None
        self._camera = None

    def open(self) -> None:
        import mujoco

        from testbed.harness.plants.cable_chain import quadrotor_plant

        gates = tuple(getattr(self.scenario, "gates", ()) or ())
        model = self.scenario.model.with_gates(gates) if gates else self.scenario.model
        self._open_puppet(quadrotor_plant(self.scenario.plant_params, model))
        self._camera = mujoco.MjvCamera()
        _setup_quad_camera(self._camera, self.spec.camera, self.ref_path, self.result.series["state"])

    def draw(self, i: int) -> np.ndarray:
        states, k, t = self.result.series["state"], int(self.k[i]), float(self.times[i])
        x = states[k]
        self._puppet.set_state(x, time=t)
        if self.headings is not None:
            _aim_chase(self._camera, x, self.headings[i])
        scene = self._renderer.scene
        self._renderer.update_scene(self._puppet.data, self._camera)
        _add_segments(scene, *self.grid, (0.55, 0.6, 0.66, 1.0), 1.0)
        _add_polyline(scene, self.ref_path, (0.1, 0.8, 0.2, 1.0), 2.0)  # opaque: no sorted pass
        k0 = max(0, k - self.trail_samples)
        trail = np.vstack([states[k0 : k : self.trail_stride, 0:3], states[k : k + 1, 0:3]])
        _add_polyline(scene, trail, (0.15, 0.45, 1.0, 1.0), 3.0)
        lines = []
        if self.wind is not None and np.all(np.isfinite(self.wind[k])):
            _add_arrow(scene, *wind_arrow(x[0:3], self.wind[k]), WIND_ARROW_RGBA, 0.03)
            lines = [f"wind {np.linalg.norm(self.wind[k]):5.2f} m/s"]
        err = np.linalg.norm(x[0:3] - self.reference.sample(t).position) if self.spec.overlay else 0.0
        return self._finish(i, [f"speed {np.linalg.norm(x[3:6]):5.2f} m/s", f"position error {err:6.3f} m", *lines])


def render_quadrotor_run(
    result,
    scenario,
    out: str | Path,
    spec: VideoSpec = VideoSpec(),
    *,
    reference=None,
    workers: int | None = None,
    progress: bool = False,
) -> Path:
    """Render a quadrotor RunResult (either plant) to ``out`` (.mp4) on ``workers`` processes
    (default: all cores). Returns the path."""
    spec.check(QUAD_CAMERAS)
    out = check_output_path(out)
    return write_video(
        QuadrotorFrames(result, scenario, spec, reference), out, spec.fps, workers=workers, progress=progress
    )


def _floor_grid(points: np.ndarray, *, spacing: float = 2.0, margin: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """2 m floor grid lines covering the flight area as (starts, ends) (n, 3) [m], 1 cm above
    the floor (closer, they would z-fight with it in the depth buffer tens of metres away)."""
    lo = np.floor(points[:, :2].min(axis=0) - margin)
    hi = np.ceil(points[:, :2].max(axis=0) + margin)
    lines = [((x, lo[1], 0.01), (x, hi[1], 0.01)) for x in np.arange(lo[0], hi[0] + 1e-9, spacing)]
    lines += [((lo[0], y, 0.01), (hi[0], y, 0.01)) for y in np.arange(lo[1], hi[1] + 1e-9, spacing)]
    return np.array([a for a, _ in lines]), np.array([b for _, b in lines])


def _setup_quad_camera(camera, kind: str, ref_path: np.ndarray, states: np.ndarray) -> None:
    import mujoco

    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    if kind == "overview":
        pts = np.vstack([ref_path, states[:, 0:3]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        camera.lookat[:] = 0.5 * (lo + hi)
        camera.distance = 1.3 * max(np.linalg.norm(hi - lo), 3.0)
        camera.azimuth, camera.elevation = -60.0, -35.0
    else:
        camera.distance, camera.elevation = 3.5, -18.0


def _next_heading(v: np.ndarray, heading: float | None) -> float:
    """Chase-camera azimuth [deg] behind the horizontal velocity ``v`` (2,) [m/s], smoothed
    from the previous frame's ``heading``; it holds still below 0.5 m/s."""
    target = (
        float(np.degrees(np.arctan2(v[1], v[0])))
        if np.linalg.norm(v) > 0.5
        else (heading if heading is not None else 0.0)
    )
    if heading is None:
        heading = target
    return heading + 0.15 * ((target - heading + 180.0) % 360.0 - 180.0)


def _chase_headings(velocities: np.ndarray) -> np.ndarray:
    """The chase azimuth of every frame (n,) [deg] from its horizontal velocity (n, 2), computed
    up front so any segment of the video can be drawn on its own."""
    out, heading = np.empty(len(velocities)), None
    for i, v in enumerate(velocities):
        heading = out[i] = _next_heading(v, heading)
    return out


def _aim_chase(camera, x: np.ndarray, heading: float) -> None:
    """Look at the vehicle at state ``x`` from the chase azimuth ``heading`` [deg]."""
    camera.lookat[:] = x[0:3]
    camera.azimuth = heading


def iter_frames(path: str | Path) -> Iterator[np.ndarray]:
    """Decode a video's frames one by one (for tests and checks)."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(path))
    try:
        yield from reader
    finally:
        reader.close()


# --- wing section ---------------------------------------------------------------------------
class WingFrames(_PuppetFrames):
    """The frames of a wing RunResult (either plant) with the MuJoCo wing as a puppet: plunge,
    pitch and flap motion, with t, h, α, β in the overlay. Picklable until ``open()``."""

    def __init__(self, result, spec: VideoSpec, params="default") -> None:
        super().__init__(result, spec)
        self.params = params

    def open(self) -> None:
        from testbed.harness.plants.wing_mujoco import MujocoWingPlant

        self._open_puppet(MujocoWingPlant(params=self.params))

    def draw(self, i: int) -> np.ndarray:
        x = self.result.series["state"][int(self.k[i])].copy()
        limit = self._puppet.params.flap_limit
        x[4] = np.clip(x[4], -limit, limit)
        self._puppet.reset(x)
        self._renderer.update_scene(self._puppet.data, camera=self.spec.camera)
        return self._finish(
            i, [f"h {1e3 * x[0]:+7.2f} mm   alpha {np.degrees(x[1]):+6.2f} deg", f"flap {np.degrees(x[4]):+6.2f} deg"]
        )


def render_wing_run(
    result,
    out: str | Path,
    spec: VideoSpec = VideoSpec(camera="side"),
    *,
    params="default",
    workers: int | None = None,
    progress: bool = False,
) -> Path:
    """Render a wing RunResult (either plant) to ``out`` (.mp4) on ``workers`` processes
    (default: all cores). Returns the path."""
    spec.check(WING_CAMERAS)
    out = check_output_path(out)
    return write_video(WingFrames(result, spec, params), out, spec.fps, workers=workers, progress=progress)
