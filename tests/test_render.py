"""Headless rendering: real pixels, the vehicle where the chase camera should put it, videos
that decode with the expected frame count, and clear errors before any simulation."""

import mujoco
import numpy as np
import pytest

from testbed.app.cli import main
from testbed.app.controller_registry import make_controller
from testbed.core import TestbedError
from testbed.harness.render import VideoSpec, check_output_path, iter_frames, make_renderer, render_quadrotor_run
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario


@pytest.fixture(scope="module")
def hover_run():
    scenario = get_scenario("hover_slung_load").with_(duration=2.0)
    return scenario, run_scenario(scenario, make_controller("pd", scenario))


def test_video_decodes_with_the_expected_frames_and_size(hover_run, tmp_path):
    scenario, result = hover_run
    path = render_quadrotor_run(result, scenario, tmp_path / "v.mp4", VideoSpec(width=320, height=240, fps=10))
    frames = list(iter_frames(path))
    assert len(frames) == 2 * 10
    assert frames[0].shape == (240, 320, 3)
    assert frames[0].std() > 10  # not blank


@pytest.mark.slow  # 10 s of video (4 s); frame counts and segments stay tested on shorter runs
def test_ten_second_run_writes_ten_times_fps_frames(tmp_path):
    scenario = get_scenario("hover_offset").with_(duration=10.0)
    result = run_scenario(scenario, make_controller("pd", scenario), plant="analytic")
    path = render_quadrotor_run(
        result, scenario, tmp_path / "ten.mp4", VideoSpec(width=160, height=128, fps=5, overlay=False)
    )
    assert sum(1 for _ in iter_frames(path)) == 10 * 5


def test_chase_camera_puts_the_vehicle_near_the_image_centre():
    from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor
    from testbed.harness.render import _aim_chase, _chase_headings, _setup_quad_camera

    plant = MujocoQuadrotor()
    try:
        x = plant.hover_state(position=(3.0, -2.0, 4.0))
        x[3:6] = [2.0, 1.0, 0.0]
        plant.set_state(x)
        camera = mujoco.MjvCamera()
        _setup_quad_camera(camera, "chase", np.zeros((2, 3)), x[None, :])
        _aim_chase(camera, x, _chase_headings(x[None, 3:5])[0])
        with make_renderer(plant.model, width=320, height=240) as r:
            r.update_scene(plant.data, camera)
            with_vehicle = r.render().astype(float)
            option = mujoco.MjvOption()
            option.geomgroup[2] = 0  # the vehicle's geoms
            r.update_scene(plant.data, camera, scene_option=option)
            without = r.render().astype(float)
    finally:
        plant.close()
    mask = np.abs(with_vehicle - without).sum(axis=2) > 30
    assert mask.sum() > 50  # the vehicle is visible...
    rows, cols = np.nonzero(mask)
    assert abs(cols.mean() - 160) < 0.15 * 320  # ...and near the centre
    assert abs(rows.mean() - 120) < 0.15 * 240


def test_bad_video_options_fail_before_any_simulation(tmp_path, capsys):
    assert (
        main(["render", "hover_offset", "--controller", "pd", "--camera", "top", "--out", str(tmp_path / "a.mp4")]) == 2
    )
    assert "unknown camera 'top'" in capsys.readouterr().err
    assert main(["render", "hover_offset", "--controller", "pd", "--out", str(tmp_path / "no" / "a.mp4")]) == 2
    assert "does not exist" in capsys.readouterr().err
    locked = tmp_path / "locked.mp4"
    locked.write_bytes(b"")
    locked.chmod(0o444)
    import os

    if os.geteuid() != 0:  # root can write anyway
        with pytest.raises(TestbedError, match="cannot write"):
            check_output_path(locked)
    directory = tmp_path / "dir.mp4"
    directory.mkdir()
    with pytest.raises(TestbedError, match="cannot write"):
        check_output_path(directory)
    with pytest.raises(TestbedError, match="must end in .mp4"):
        check_output_path(tmp_path / "a.avi")


def test_missing_gl_library_names_the_package(monkeypatch):
    def broken(*a, **k):
        raise AttributeError("'NoneType' object has no attribute 'glGetError'")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    from testbed.harness.plants.mujoco_callbacks import compile_model

    model = compile_model("<mujoco/>")
    with pytest.raises(TestbedError, match="libosmesa6"):
        make_renderer(model, width=64, height=64)


def test_wing_video_shows_the_section_moving(tmp_path):
    from testbed.core import Command, ExitStatus
    from testbed.harness.plants.wing_mujoco import MujocoWingPlant
    from testbed.harness.render import render_wing_run
    from testbed.harness.results import RunResult

    plant = MujocoWingPlant(conditions=12.0)
    xs, ts = [plant.state], [0.0]
    for _ in range(1000):
        plant.step(Command(np.array([0.0])))
        xs.append(plant.state)
        ts.append(plant.time)
    plant.close()
    result = RunResult(
        "wing", "open-loop", "mujoco", ExitStatus.FINISHED, "", 0, {}, {"time": np.array(ts), "state": np.array(xs)}
    )
    path = render_wing_run(
        result, tmp_path / "w.mp4", VideoSpec(camera="side", width=320, height=240, fps=10, overlay=False)
    )
    frames = [f.astype(float) for f in iter_frames(path)]
    assert len(frames) == 10
    # the pitching, plunging section changes the picture from frame to frame
    assert np.abs(frames[0] - frames[3]).mean() > 0.5
    with pytest.raises(TestbedError, match="unknown camera 'chase'"):
        render_wing_run(result, tmp_path / "x.mp4", VideoSpec(camera="chase"))


def test_render_from_a_fresh_shell_without_mujoco_gl(tmp_path):
    """The CLI picks the headless backend itself (before mujoco is imported)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "TESTBED_GL_BACKEND")}
    out = tmp_path / "w.mp4"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "testbed",
            "render",
            "wing_lco_12",
            "--controller",
            "wing-nmpc",
            "--out",
            str(out),
            "--fps",
            "5",
            "--width",
            "160",
            "--height",
            "128",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert sum(1 for _ in iter_frames(out)) == 8 * 5


def test_segments_cover_every_frame_once():
    from testbed.harness.video import MIN_SECONDS_PER_SEGMENT, segment_bounds, segment_count

    for n, k in [(600, 2), (601, 3), (7, 7), (10, 1)]:
        bounds = segment_bounds(n, k)
        assert bounds[0][0] == 0 and bounds[-1][1] == n and len(bounds) == k
        assert all(b[1] == c[0] for b, c in zip(bounds, bounds[1:]))
        sizes = [b - a for a, b in bounds]
        assert max(sizes) - min(sizes) <= 1
    fps = 10
    assert segment_count(int(3 * MIN_SECONDS_PER_SEGMENT * fps), fps, 8) == 3  # no segment under the minimum
    assert segment_count(5, fps, 4) == 1
    with pytest.raises(TestbedError, match="render workers must be >= 1"):
        segment_count(100, fps, 0)


def test_video_drawn_in_segments_equals_the_single_process_video(tmp_path):
    """Two worker processes, each drawing half the frames (the chase heading computed up front),
    give the pictures one process draws: each decoded frame is as close to the directly drawn
    frame as the single-process video's (h264's own loss), and the two halves join seamlessly."""
    from testbed.harness.render import QuadrotorFrames

    scenario = get_scenario("race1_slung_load").with_(duration=4.0)
    result = run_scenario(scenario, make_controller("pd", scenario), plant="analytic")
    spec = VideoSpec(width=160, height=128, fps=10)
    one = list(iter_frames(render_quadrotor_run(result, scenario, tmp_path / "one.mp4", spec, workers=1)))
    two = list(iter_frames(render_quadrotor_run(result, scenario, tmp_path / "two.mp4", spec, workers=2)))
    source = QuadrotorFrames(result, scenario, spec)
    source.open()
    try:
        drawn = [source.draw(i).astype(float) for i in range(source.n_frames)]
    finally:
        source.close()
    assert len(one) == len(two) == len(drawn) == 40
    loss_one = np.array([np.abs(f - d).mean() for f, d in zip(one, drawn)])
    loss_two = np.array([np.abs(f - d).mean() for f, d in zip(two, drawn)])
    assert np.all(loss_two <= 1.25 * loss_one + 0.5), (loss_one, loss_two)
    neighbour = np.abs(drawn[19] - drawn[21]).mean()  # frames 19 | 20 straddle the segment boundary
    assert loss_two[19] < neighbour and loss_two[20] < neighbour
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mp4", "two.mp4"]  # no segments left behind


def test_a_failing_render_worker_leaves_no_video(tmp_path):
    from testbed.harness.video import write_video

    with pytest.raises(TestbedError, match="render worker failed: RuntimeError: frame 13 cannot be drawn"):
        write_video(_FailingFrames(), tmp_path / "bad.mp4", fps=5, workers=2)
    assert list(tmp_path.iterdir()) == []


class _FailingFrames:
    """A picklable frame source whose frame 13 fails (in whichever worker draws it)."""

    n_frames = 20

    def open(self):
        pass

    def draw(self, i):
        if i == 13:
            raise RuntimeError("frame 13 cannot be drawn")
        return np.full((32, 32, 3), 10 * i, dtype=np.uint8)

    def close(self):
        pass


def test_gl_loads_only_when_a_frame_is_rendered():
    """A flight's process does not load PyOpenGL (~0.6 s of its start); the first renderer loads
    the chosen backend and draws; a user's own MUJOCO_GL=disable stays a clear error."""
    import os
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from testbed.harness.scenarios import get_scenario\n"
        "plant = get_scenario('hover_offset').build('mujoco', seed=0)[0]\n"
        "print('OpenGL' in sys.modules)\n"
        "from testbed.harness.render import make_renderer\n"
        "with make_renderer(plant.model, width=64, height=48) as r:\n"
        "    r.update_scene(plant.data)\n"
        "    print('OpenGL' in sys.modules, int(r.render().max() > 0))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "TESTBED_GL_BACKEND"}
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, check=True)
    assert run.stdout.split() == ["False", "True", "1"]
    off = subprocess.run(
        [sys.executable, "-c", code], env={**env, "MUJOCO_GL": "disable"}, capture_output=True, text=True, timeout=300
    )
    assert off.returncode != 0 and "no OpenGL for headless rendering (MUJOCO_GL=disable" in off.stderr
