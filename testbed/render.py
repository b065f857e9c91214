"""Headless video of runs (SPEC §12): OSMesa by default, EGL where available.

A run is rendered by replaying its logged states into a MuJoCo model used as a puppet (set the
state, ``mj_forward``, render), so a run on the analytic twin can be watched exactly like one
on the MuJoCo plant. Frames are rendered at the video's rate, not every physics step, and
streamed to imageio-ffmpeg one by one (never buffered whole).

Quadrotor videos show the gates, the reference path (green), the flown trail (blue), the cable
and payload, with a chase camera (or a fixed overview) and a small overlay with time, speed and
position error.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from testbed.core import TestbedError

log = logging.getLogger(__name__)

QUAD_CAMERAS = ("chase", "overview")
WING_CAMERAS = ("side", "three_quarter")
_GL_HINT = ("install the software renderer with `sudo apt-get install -y libosmesa6` (Debian/Ubuntu), "
            "or set MUJOCO_GL=egl on a machine with EGL")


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
            raise TestbedError(f"video size {self.width}x{self.height}: width and height must be multiples "
                               "of 16 px (e.g. 640x480, 1280x720) for the h264 encoder")
        if not 1 <= self.fps <= 240:
            raise TestbedError(f"fps must be between 1 and 240, got {self.fps}")


def check_output_path(path: str | Path) -> Path:
    """Refuse a video path in a missing folder or an unwritable file, before any simulation."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise TestbedError(f"video path {path} must end in .mp4")
    if not path.parent.is_dir():
        raise TestbedError(f"folder {path.parent} does not exist: create it (mkdir -p {path.parent}) "
                           "or choose another --out")
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise TestbedError(f"cannot write {path}: {exc.strerror}; choose another --out") from None
    if not existed:
        path.unlink()
    return path


def make_renderer(model, *, width: int, height: int):
    """A ``mujoco.Renderer``; a missing GL library is a clear error naming the package."""
    import mujoco
    backend = os.environ.get("MUJOCO_GL", "")  # chosen in testbed/__init__ before mujoco loads
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except (AttributeError, ImportError, OSError, RuntimeError) as exc:
        raise TestbedError(f"no OpenGL for headless rendering (MUJOCO_GL={backend}: {exc}); {_GL_HINT}") from None


def _open_writer(path: Path, fps: int):
    import imageio.v2 as imageio
    # x264 "ultrafast", one thread: on two cores the encoder otherwise competes with the software
    # rasteriser for the CPU; the files stay small (these scenes are mostly flat colour).
    return imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=16,
                              ffmpeg_log_level="error", ffmpeg_params=["-preset", "ultrafast", "-threads", "1"])


# --- scene decorations ----------------------------------------------------------------------
def _add_polyline(scene, points: np.ndarray, rgba, width: float) -> None:
    """Line segments through ``points`` (n, 3) [m]; ``width`` in pixels. Lines cost ~100x less
    than capsules in software GL; degenerate segments are skipped."""
    import mujoco
    points = np.asarray(points, dtype=float)
    if len(points) < 2:
        return
    keep = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
    starts, ends = points[:-1][keep], points[1:][keep]
    room = scene.maxgeom - scene.ngeom
    color = np.asarray(rgba, dtype=np.float32)
    zeros3, zeros9 = np.zeros(3), np.zeros(9)
    line = mujoco.mjtGeom.mjGEOM_LINE
    for a, b in zip(starts[:room], ends[:room]):
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, line, zeros3, zeros3, zeros9, color)
        mujoco.mjv_connector(g, line, width, a, b)
        scene.ngeom += 1


def _overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    try:
        font = ImageFont.load_default(size=max(12, frame.shape[0] // 32))
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    pad = 6
    boxes = [draw.textbbox((0, 0), line, font=font) for line in lines]
    w = max(b[2] for b in boxes) + 2 * pad
    h = sum(b[3] - b[1] + 4 for b in boxes) + 2 * pad
    draw.rectangle([4, 4, 4 + w, 4 + h], fill=(0, 0, 0, 140))
    y = 4 + pad
    for line, box in zip(lines, boxes):
        draw.text((4 + pad, y), line, fill=(255, 255, 255, 255), font=font)
        y += box[3] - box[1] + 4
    return np.asarray(img)


def _stream_video(out: Path, spec: VideoSpec, renderer, t_log: np.ndarray, draw, *, progress: bool) -> None:
    """Draw a frame at each video time (``draw(t, k)``, k the logged sample nearest t) and
    stream it to the encoder; closes the writer and the renderer whatever happens."""
    dt_log = float(t_log[1] - t_log[0]) if len(t_log) > 1 else 1.0
    times = frame_times(float(t_log[-1]) if len(t_log) else 0.0, spec.fps)
    writer = _open_writer(out, spec.fps)
    bar = _bar(len(times), "render", progress)
    try:
        for t in times:
            writer.append_data(draw(float(t), min(int(round(t / dt_log)), len(t_log) - 1)))
            if bar is not None:
                bar.update(1)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
        renderer.close()


def frame_times(duration: float, fps: int) -> np.ndarray:
    """Video frame times [s]: ``round(duration * fps)`` frames at 1/fps."""
    return np.arange(int(round(duration * fps))) / fps


# --- quadrotor ------------------------------------------------------------------------------
def render_quadrotor_run(result, scenario, out: str | Path, spec: VideoSpec = VideoSpec(), *,
                         reference=None, progress: bool = False) -> Path:
    """Render a quadrotor RunResult (either plant) to ``out`` (.mp4). Returns the path."""
    import mujoco

    from testbed.plants.quadrotor import MujocoQuadrotor

    spec.check(QUAD_CAMERAS)
    out = check_output_path(out)
    reference = reference if reference is not None else scenario.reference()
    gates = tuple(getattr(scenario, "gates", ()) or ())
    puppet = MujocoQuadrotor(scenario.params, scenario.model.with_gates(gates) if gates else scenario.model)
    try:
        renderer = make_renderer(puppet.model, width=spec.width, height=spec.height)
        t_log, states = result.series["time"], result.series["state"]
        dur = float(t_log[-1]) if len(t_log) else 0.0
        dt_log = float(t_log[1] - t_log[0]) if len(t_log) > 1 else 1.0
        ref_t = np.linspace(0.0, min(getattr(reference, "duration", dur), max(dur, 1e-3)), 150)
        ref_path = np.array([reference.sample(float(t)).position for t in ref_t])
        camera = mujoco.MjvCamera()
        _setup_quad_camera(camera, spec.camera, ref_path, states)
        grid = _floor_grid(np.vstack([ref_path, states[:, 0:3]]))
        stride = max(1, int(round(0.05 / dt_log)))  # a trail point every 50 ms
        heading = None

        def draw(t: float, k: int) -> np.ndarray:
            nonlocal heading
            x = states[k]
            puppet.set_state(x, time=t)
            if spec.camera == "chase":
                heading = _chase(camera, x, heading)
            renderer.update_scene(puppet.data, camera)
            for a, b in grid:
                _add_polyline(renderer.scene, np.array([a, b]), (0.55, 0.6, 0.66, 1.0), 1.0)
            _add_polyline(renderer.scene, ref_path, (0.1, 0.8, 0.2, 0.8), 2.0)
            k0 = max(0, k - int(spec.trail_seconds / dt_log))
            _add_polyline(renderer.scene, np.vstack([states[k0:k:stride, 0:3], states[k:k + 1, 0:3]]),
                          (0.15, 0.45, 1.0, 1.0), 3.0)
            frame = renderer.render()
            if spec.overlay:
                err = np.linalg.norm(x[0:3] - reference.sample(t).position)
                frame = _overlay(frame, [f"t = {t:5.2f} s   {result.controller} / {result.plant}",
                                         f"speed {np.linalg.norm(x[3:6]):5.2f} m/s",
                                         f"position error {err:6.3f} m"])
            return frame

        _stream_video(out, spec, renderer, t_log, draw, progress=progress)
    finally:
        puppet.close()
    return out


def _floor_grid(points: np.ndarray, *, spacing: float = 2.0, margin: float = 6.0) -> list:
    """2 m floor grid lines covering the flight area (lines are nearly free to draw)."""
    lo = np.floor(points[:, :2].min(axis=0) - margin)
    hi = np.ceil(points[:, :2].max(axis=0) + margin)
    lines = [((x, lo[1], 0.001), (x, hi[1], 0.001)) for x in np.arange(lo[0], hi[0] + 1e-9, spacing)]
    lines += [((lo[0], y, 0.001), (hi[0], y, 0.001)) for y in np.arange(lo[1], hi[1] + 1e-9, spacing)]
    return [(np.array(a), np.array(b)) for a, b in lines]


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


def _chase(camera, x: np.ndarray, heading: float | None) -> float:
    """Behind the vehicle along its horizontal velocity (heading smoothed between frames)."""
    v = x[3:5]
    target = float(np.degrees(np.arctan2(v[1], v[0]))) if np.linalg.norm(v) > 0.5 else (
        heading if heading is not None else 0.0)
    if heading is None:
        heading = target
    heading += 0.15 * ((target - heading + 180.0) % 360.0 - 180.0)
    camera.lookat[:] = x[0:3]
    camera.azimuth = heading
    return heading


def _bar(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit="frame", leave=False)


def iter_frames(path: str | Path) -> Iterator[np.ndarray]:
    """Decode a video's frames one by one (for tests and checks)."""
    import imageio.v2 as imageio
    reader = imageio.get_reader(str(path))
    try:
        for frame in reader:
            yield frame
    finally:
        reader.close()


# --- wing section ---------------------------------------------------------------------------
def render_wing_run(result, out: str | Path, spec: VideoSpec = VideoSpec(camera="side"), *,
                    params="default", progress: bool = False) -> Path:
    """Render a wing RunResult (either plant) with the MuJoCo wing as a puppet: plunge, pitch
    and flap motion seen from the side, with t, h, α, β in the overlay."""
    from testbed.plants.wing import MujocoWingPlant

    spec.check(WING_CAMERAS)
    out = check_output_path(out)
    puppet = MujocoWingPlant(params=params)
    try:
        renderer = make_renderer(puppet.model, width=spec.width, height=spec.height)
        t_log, states = result.series["time"], result.series["state"]
        limit = puppet.params.flap_limit

        def draw(t: float, k: int) -> np.ndarray:
            x = states[k].copy()
            x[4] = np.clip(x[4], -limit, limit)
            puppet.reset(x)
            renderer.update_scene(puppet.data, camera=spec.camera)
            frame = renderer.render()
            if spec.overlay:
                frame = _overlay(frame, [f"t = {t:5.2f} s   {result.controller} / {result.plant}",
                                         f"h {1e3 * x[0]:+7.2f} mm   alpha {np.degrees(x[1]):+6.2f} deg",
                                         f"flap {np.degrees(x[4]):+6.2f} deg"])
            return frame

        _stream_video(out, spec, renderer, t_log, draw, progress=progress)
    finally:
        puppet.close()
    return out
