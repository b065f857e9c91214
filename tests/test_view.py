"""`testbed view` under Xvfb: the live viewer opens, flies the run and shows the vehicle where it is.

The command runs in a subprocess on a private Xvfb display with MUJOCO_GL=glfw; when its run ends
it writes the final state and camera (``--state-out``) and holds the window. The screenshot of
that window is checked against a blank frame, and against an offscreen ``mujoco.Renderer`` image
of the same state from the same camera: where the offscreen segmentation says the vehicle is (a
mask whose centre the test also finds by its own pinhole projection of the vehicle's position),
the screenshot must look like the offscreen vehicle and unlike the same view without it.
Skipped, with the reason, where no X server can be started (scripts/system_deps.sh installs one).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from testbed.harness.scenarios import get_scenario

TIMEOUT = 60.0  # s, for the whole command (it takes ~10 s on a shared 2-core box)


def _free_display() -> int:
    for n in range(90, 140):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    pytest.skip("no free X display number in :90-:139")


@pytest.fixture()
def xvfb():
    """A private Xvfb display (``:N``), 960x720 (the viewer's window is 2/3 of it: 640x480)."""
    binary = shutil.which("Xvfb")
    if binary is None:
        pytest.skip("no X server: install xvfb (sudo apt-get install -y xvfb, or scripts/system_deps.sh)")
    n = _free_display()
    proc = subprocess.Popen(
        [binary, f":{n}", "-screen", "0", "960x720x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    socket = Path(f"/tmp/.X11-unix/X{n}")
    deadline = time.monotonic() + 10.0
    while not socket.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if not socket.exists():
        proc.kill()
        pytest.skip(f"Xvfb :{n} did not start (exit status {proc.poll()})")
    try:
        yield f":{n}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _window_origin(display: str) -> tuple[int, int]:
    """The viewer window's top-left corner on the screen (xwininfo; (0, 0) without a window manager)."""
    xwininfo = shutil.which("xwininfo")
    if xwininfo is None:
        return 0, 0
    tree = subprocess.run([xwininfo, "-root", "-tree"], env={**os.environ, "DISPLAY": display}, capture_output=True)
    match = re.search(r'"MuJoCo[^"]*".*?\s(\d+)x(\d+)\+(-?\d+)\+(-?\d+)', tree.stdout.decode())
    return (int(match.group(3)), int(match.group(4))) if match else (0, 0)


def _camera(record: dict):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = record["camera"]["lookat"]
    cam.distance, cam.azimuth, cam.elevation = (record["camera"][k] for k in ("distance", "azimuth", "elevation"))
    return cam


def _project(record: dict, point: np.ndarray, fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pixel (u, v) of ``point`` (3,) [m] seen by the free camera of ``record`` (pinhole model;
    MuJoCo's free camera looks along (cos e cos a, cos e sin a, sin e) from lookat - distance · that)."""
    az, el = np.radians(record["camera"]["azimuth"]), np.radians(record["camera"]["elevation"])
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    eye = np.asarray(record["camera"]["lookat"]) - record["camera"]["distance"] * forward
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = point - eye
    f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2)
    return np.array([width / 2 + f * (d @ right) / (d @ forward), height / 2 - f * (d @ up) / (d @ forward)])


def _offscreen(record: dict, width: int, height: int, *, vehicle_at=None):
    """RGB (h, w, 3) and the vehicle's pixel mask of the recorded state, from the recorded camera."""
    import mujoco

    from testbed.harness.plants.cable_chain import quadrotor_plant
    from testbed.harness.render import make_renderer

    scenario = get_scenario("hover_offset")
    puppet = quadrotor_plant(scenario.plant_params, scenario.model)
    try:
        state = np.array(record["state"])
        if vehicle_at is not None:
            state[0:3] = vehicle_at
        puppet.set_state(state, time=record["time"])
        model = puppet.model
        model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
        renderer = make_renderer(model, width=width, height=height)
        camera = _camera(record)
        renderer.update_scene(puppet.data, camera)
        rgb = renderer.render().copy()
        renderer.enable_segmentation_rendering()
        renderer.update_scene(puppet.data, camera)
        seg = renderer.render()
        renderer.close()
        ids, types = seg[..., 0], seg[..., 1]
        geom = types == int(mujoco.mjtObj.mjOBJ_GEOM)
        body = np.where(geom, model.geom_bodyid[np.clip(ids, 0, model.ngeom - 1)], 0)
        return rgb, geom & (body > 0), float(model.vis.global_.fovy)
    finally:
        puppet.close()


def test_view_shows_the_vehicle_where_it_projects(xvfb, tmp_path):
    pytest.importorskip("glfw", reason="the interactive viewer needs the glfw package")
    from PIL import ImageGrab

    state_file = tmp_path / "state.json"
    env = {**os.environ, "DISPLAY": xvfb, "MUJOCO_GL": "glfw"}
    cmd = [sys.executable, "-m", "testbed", "view", "hover_offset", "--controller", "pd", "--duration", "1.5"]
    cmd += ["--hold", "2", "--camera", "fixed", "--state-out", str(state_file)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + TIMEOUT
        while not state_file.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert state_file.exists(), f"no state written; exit {proc.poll()}: {proc.stdout.read().decode()[-2000:]}"
        time.sleep(0.5)  # a few frames of the hold: the final state is on screen
        shot = np.asarray(ImageGrab.grab(xdisplay=xvfb).convert("RGB")).astype(float)
        out, _ = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out.decode()[-2000:]
    assert "status: finished" in out.decode()

    record = json.loads(state_file.read_text())
    width, height = record["viewport"]
    x0, y0 = _window_origin(xvfb)
    frame = shot[y0 : y0 + height, x0 : x0 + width]
    assert frame.shape == (height, width, 3)
    # not blank: a blank frame is one colour
    assert frame.std(axis=(0, 1)).max() > 10.0 and np.mean(np.any(frame != frame[0, 0], axis=2)) > 0.5

    rgb, mask, fovy = _offscreen(record, width, height)
    assert mask.sum() > 200, "the vehicle should cover a few hundred pixels from 3 m"
    rows, cols = np.nonzero(mask)
    centre = np.array([cols.mean(), rows.mean()])
    projected = _project(record, np.array(record["state"][0:3]), fovy, width, height)
    assert np.linalg.norm(centre - projected) < 15.0, (centre, projected)

    far = np.array(record["state"][0:3]) + [0.0, 0.0, -50.0]  # the same view with the vehicle out of it
    empty, _, _ = _offscreen(record, width, height, vehicle_at=far)
    to_vehicle = np.median(np.abs(frame[mask] - rgb[mask]).mean(axis=1))
    to_empty = np.median(np.abs(frame[mask] - empty[mask]).mean(axis=1))
    assert to_vehicle < 30.0 and to_empty > 2 * to_vehicle + 20.0, (to_vehicle, to_empty)
