"""Rendered videos: the pose shown is the physics, frames move, videos decode, failures are clear.

Rendering runs in subprocesses through the command line: MuJoCo fixes its
OpenGL backend when ``mujoco`` is first imported, and in a pytest process
another test module imports it first (without ``MUJOCO_GL``). The pose and
composition tests need no OpenGL and run here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from helpers import fresh_python
from models.conventions import CORNERS, IS_FRONT
from models.mjcf import NAMES
from sim.render.gl import _LIBRARIES, _loadable
from sim.render.scene import GROUND_PERIOD, RenderScene, frame_poses, frame_times
from sim.render.video import VIDEO_NAME, FrameComposer, VideoOptions, layout
from sim.scenario import Scenario, simulate

# Forces "no EGL driver": glvnd's libEGL finds no vendor library to load.
NO_EGL_DRIVER = {"MUJOCO_GL": "egl", "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent.json"}


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    full_env = {**os.environ, "MUJOCO_GL": "egl", **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=full_env,
    )


def decode(path: Path) -> tuple[dict, np.ndarray]:
    """Metadata and frames, shape (n, height, width, 3), of a video (ffmpeg of imageio-ffmpeg)."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]
    return meta, np.stack(frames)


@pytest.fixture(scope="module")
def reproduced(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, subprocess.CompletedProcess]:
    """``suspension reproduce`` of one second, with its video."""
    out = tmp_path_factory.mktemp("reproduce")
    return out, run_cli("reproduce", "--out", str(out), "--duration", "1", "--quiet")


@pytest.fixture(scope="module")
def short_run():
    """Half a second on a random road, left and right tracks independent: it rolls and pitches."""
    road = {"type": "iso8608", "road_class": "D", "speed": 20.0, "seed": 3, "correlation": 0.0,
            "dx": 0.05}  # fmt: skip
    return simulate(Scenario(name="rough", road=road, duration=0.5, settle=0.25))


def test_reproduce_writes_the_comparison_video(reproduced) -> None:
    out, result = reproduced
    assert result.returncode == 0, result.stderr
    assert "ms per frame" in result.stdout  # the per-frame cost is reported
    meta, frames = decode(out / VIDEO_NAME)
    # 1 s recorded at 1 kHz ends at t = 0.999 s: frames at 0, 1/30, ..., 29/30 s.
    assert frames.shape == (30, 540, 1280, 3)
    assert meta["codec"] == "h264" and meta["fps"] == pytest.approx(30.0)
    assert not list(out.glob(".*.mp4")), "temporary video left behind"
    grid = layout(1280, 540, 3)
    for x in grid.panel_x:  # three rendered, non-blank panels
        panel = frames[15, : grid.panel_height, x : x + grid.panel_width]
        assert panel.std() > 20.0, "panel looks blank"


def test_rendered_frames_change_and_show_the_exaggeration(reproduced, tmp_path: Path) -> None:
    out, _ = reproduced
    video = tmp_path / "passive.mp4"
    result = run_cli(
        "render", str(out / "passive.npz"), "--out", str(video), "--width", "320",
        "--height", "180", "--fps", "10", "--exaggerate", "3", "--camera", "side", "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    _, frames = decode(video)
    assert frames.shape == (10, 180, 320, 3)  # t = 0, 0.1, ..., 0.9 s
    grid = layout(320, 180, 1)
    panels = frames[:, : grid.panel_height].astype(float)
    # Not blank: a uniform image has std 0; the scene has sky, grass, road, car.
    assert panels.std(axis=(1, 2, 3)).min() > 20.0
    # Moving: the ground slides 2 m between frames at 20 m/s and 10 fps.
    change = np.abs(np.diff(panels, axis=0)).mean(axis=(1, 2, 3))
    assert change.min() > 2.0, change
    # The cursor moves along the chart: the chart rows differ frame to frame.
    chart = frames[:, grid.panel_height :].astype(float)
    assert np.abs(np.diff(chart, axis=0)).max(axis=(1, 2, 3)).min() > 100.0
    # The dark-red "vertical motion x3" note sits top right over the blue sky.
    corner = panels[:, 4:18, -60:-6].mean(axis=(0, 1, 2))
    assert corner[0] > corner[2] + 20.0, corner


@pytest.mark.parametrize("forcing", ["egl_without_driver", "osmesa_missing"])
def test_missing_driver_keeps_other_outputs(forcing: str, tmp_path: Path) -> None:
    if forcing == "osmesa_missing":
        if all(_loadable(group) for group in _LIBRARIES["osmesa"]):
            pytest.skip("OSMesa is installed here")
        env = {"MUJOCO_GL": "osmesa"}  # importing mujoco itself fails without the library
    else:
        env = NO_EGL_DRIVER
    earlier = tmp_path / VIDEO_NAME
    earlier.write_bytes(b"an earlier run's video")  # of data this run replaces
    result = run_cli("reproduce", "--out", str(tmp_path), "--duration", "1", "--quiet", env=env)
    assert result.returncode == 3, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "cannot render" in lines[0] and f"MUJOCO_GL={env['MUJOCO_GL']}" in lines[0]
    assert "apt-get install" in lines[0]  # and how to fix it
    # The earlier video was left beside the new data, unsaid; now it goes, and the line says so.
    removed = f"; removed the earlier run's {earlier}: it showed the data now replaced"
    assert lines[0].endswith(removed) and not earlier.exists()
    for name in ("metrics.json", "metrics.md", "fig8_body_acceleration.png", "passive.npz"):
        assert (tmp_path / name).is_file(), name
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob(".*.mp4"))


def test_render_without_driver_exits_1_with_one_line(reproduced, tmp_path: Path) -> None:
    out, _ = reproduced
    video = tmp_path / "v.mp4"
    result = run_cli("render", str(out / "passive.npz"), "--out", str(video), env=NO_EGL_DRIVER)
    assert result.returncode == 1
    assert len(result.stderr.strip().splitlines()) == 1 and "cannot render" in result.stderr
    assert not video.exists()


def test_render_into_a_redirected_stderr_writes_one_progress_line(tmp_path: Path) -> None:
    """Not a terminal: the finished bar only (was one line per twentieth of the frames)."""
    run = simulate(Scenario(name="s", engine="linear", duration=0.7, settle=0.1))
    source = run.save(tmp_path / "run.npz")
    video = tmp_path / "v.mp4"
    result = run_cli("render", str(source), "--out", str(video), "--width", "128",
                     "--height", "96")  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("video [" + "#" * 28 + "] 21/21 "), lines
    assert video.is_file()


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_a_video_that_cannot_be_written_names_the_path_given(tmp_path: Path) -> None:
    """No file can be made in /proc: the line named the temporary '.x.mp4.<pid>...'."""
    run = simulate(Scenario(name="s", engine="linear", duration=0.2, settle=0.1))
    source = run.save(tmp_path / "run.npz")
    result = run_cli("render", str(source), "--out", "/proc/x.mp4", "--width", "128",
                     "--height", "96", "--quiet")  # fmt: skip
    # Root may write in /proc (os.access): the write fails (1); others are refused first (2).
    assert result.returncode == (1 if os.access("/proc", os.W_OK) else 2), result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "'/proc/x.mp4'" in lines[0] and ".tmp" not in lines[0], lines


_SEAM_CHECK = """
import mujoco, numpy as np
from models.params import VehicleParams
from sim.render.gl import make_renderer
from sim.render.scene import GROUND_PERIOD, RenderScene
scene = RenderScene(VehicleParams.paper(), width=160, height=120)
renderer = make_renderer(scene.model, width=160, height=120)
data = scene.new_data()
ground = scene.model.body("ground").mocapid[0]
for camera in ("chase", "side", "rear"):
    images = []
    for shift in (0.0, -GROUND_PERIOD, -GROUND_PERIOD / 2):
        data.mocap_pos[ground, 0] = shift
        mujoco.mj_forward(scene.model, data)
        renderer.update_scene(data, camera=camera)
        images.append(renderer.render().astype(float))
    print(np.abs(images[1] - images[0]).mean(), np.abs(images[2] - images[0]).mean())
"""


def test_ground_repeats_over_its_period_so_wrapping_shows_no_seam() -> None:
    # The ground slides back modulo GROUND_PERIOD; every texture, mark and post on
    # it must repeat over that length or the video jumps at each wrap.
    for line in fresh_python(_SEAM_CHECK, MUJOCO_GL="egl").splitlines():
        full, half = map(float, line.split())
        # A full period: the same image but for the planes' far edges in the fog
        # (measured 0.01-0.15 grey levels); half a period moves the pattern (> 3).
        assert full < 0.5 and half > 2.0, (full, half)


def test_cli_import_leaves_mujoco_for_the_backend_choice() -> None:
    # main() picks MUJOCO_GL before anything imports mujoco; importing the CLI must not.
    fresh_python("import sys, sim.cli; assert 'mujoco' not in sys.modules, 'mujoco imported'")


def test_render_pose_is_the_recorded_physics(short_run) -> None:
    traj, params = short_run, short_run.params
    angles = np.abs(traj.x[:, 1:3]).max(axis=0)
    assert angles.min() > 1e-4  # roll and pitch both excited: both conventions are checked
    scene = RenderScene(params, width=64, height=64)
    data = scene.new_data()
    corner_site = [scene.model.site(n).id for n in NAMES.corner_sites]
    hub_site = [scene.model.site(n).id for n in NAMES.hub_sites]
    samples = np.arange(0, len(traj.t), 50)
    # Recorded extensions use the exact corner geometry, so at x1 the render pose
    # reproduces them to rounding. Scaled by 4, the angles enter through sines:
    # |sin 4a - 4 sin a| <= 10 a^3, times a 1.7 m lever arm, below 2e-5 m here.
    theta = angles.max()
    for exaggerate, atol in ((1.0, 1e-12), (4.0, 20.0 * theta**3 + 1e-12)):
        poses = frame_poses(
            traj.t, traj.x, traj.road, traj.t[samples], params=params, speed=20.0,
            exaggerate=exaggerate,
        )  # fmt: skip
        for k, i in enumerate(samples):
            scene.set_pose(data, poses, k)
            corner_z = data.site_xpos[corner_site, 2] - params.ride_height
            wheel = data.site_xpos[hub_site, 2] - params.wheel_radius
            np.testing.assert_allclose(corner_z - wheel, exaggerate * traj.ext[i], atol=atol)
            np.testing.assert_allclose(wheel, exaggerate * traj.x[i, 3:], atol=1e-12)
            pads = data.mocap_pos[scene.model.body(NAMES.roads[0]).mocapid[0], 2]
            assert pads == pytest.approx(exaggerate * traj.road[i, 0], abs=1e-12)
            ground = scene.model.body("ground").mocapid[0]
            # the road's long waves lift the ground (its origin on the tilted plane)
            x0, slope = poses.ground_x[k], poses.ground_slope[k]
            assert data.mocap_pos[ground, 2] == poses.ground_z[k] + slope * x0


def test_tyres_roll_on_the_moving_ground_without_skidding(short_run) -> None:
    params, r = short_run.params, short_run.params.wheel_radius
    scene = RenderScene(params, width=64, height=64)
    data = scene.new_data()
    speed, dt = 20.0, 1e-3
    times = np.array([0.1, 0.1 + dt])
    poses = frame_poses(short_run.t, short_run.x, short_run.road, times, params=params, speed=speed)
    ground = scene.model.body("ground").mocapid[0]
    for corner in CORNERS:
        scene.set_pose(data, poses, 0)
        body = data.body(f"spin_{corner}")
        rot0 = body.xmat.reshape(3, 3).copy()
        local = rot0.T @ np.array([0.0, 0.0, -r])  # the tyre point touching the road now
        contact0, ground0 = body.xpos + rot0 @ local, data.mocap_pos[ground, 0]
        scene.set_pose(data, poses, 1)
        body = data.body(f"spin_{corner}")
        contact1 = body.xpos + body.xmat.reshape(3, 3) @ local
        ground_dx = data.mocap_pos[ground, 0] - ground0
        # The ground slides back by speed * dt (no wrap in 1 ms: the period is 24 m).
        assert ground_dx == pytest.approx(-speed * dt, rel=1e-9)
        # The contact point moves with it, to first order in the turn theta = 0.067
        # rad: r (theta - sin theta) = 1.5e-5 m of 0.02 m. A wheel turning the wrong
        # way would move it +0.02 m.
        assert contact1[0] - contact0[0] == pytest.approx(ground_dx, abs=3e-5)
    assert speed * dt < GROUND_PERIOD


def test_the_ground_follows_a_hill_and_not_a_bump() -> None:
    """Each axle's ground level is the road's mean under its wheels over a 1 s window:
    on a 2 m hill over 6 s it stays within 4.51 cm of the road (the pads on it, not
    on 2 m posts); on the paper's sine and on a 5 cm bump it moves by millimetres, and
    the pads show the road as before. Checked against the road itself, sampled finely,
    and the window's closed forms."""
    from sim.render.scene import GROUND_FOLLOWS_S, window_mean

    assert GROUND_FOLLOWS_S == 1.0  # the bounds below are for this window
    t = np.linspace(0.0, 8.0, 8001)
    hill = np.where((t > 0.5) & (t < 6.5), 1.0 - np.cos(2 * np.pi * (t - 0.5) / 6.0), 0.0)
    times = frame_times(8.0, 30.0)
    gap = np.abs(window_mean(t, hill, times) - np.interp(times, t, hill))
    # At the top a centred mean of 1 - cos(w t) over 2h falls short by sin(w h) / (w h)
    # of the cosine: 4.51 cm here (the trapezoids on a 1 ms grid, to 0.1 %).
    w, h = 2 * np.pi / 6.0, GROUND_FOLLOWS_S / 2
    assert gap.max() == pytest.approx(1.0 - np.sin(w * h) / (w * h), rel=1e-3)
    omega, delay = 13.0, 0.133  # the paper's sine, the rear wheels delayed
    inside = (times > 1.0) & (times < 7.0)
    for wave in (
        0.02 * np.sin(omega * t),
        np.where(t >= delay, 0.02 * np.sin(omega * (t - delay)), 0.0),
    ):
        level = np.abs(window_mean(t, wave, times))
        # a centred mean of a sine keeps sin(omega h) / (omega h) of it: 0.66 mm of the
        # 20 mm (the 30 fps frames meet its crest to 0.3 %); within a second of the run's
        # start or end, where the window holds part of a period, 3.2 mm (measured)
        assert level[inside].max() == pytest.approx(
            0.02 * abs(np.sin(omega * h) / (omega * h)), rel=5e-3
        )
        assert level.max() < 3.5e-3
    assert window_mean(t[:1], hill[:1] + 0.3, times[:3]).tolist() == [0.3] * 3  # one sample

    # A 5 cm, 50 ms raised cosine: inside one window the mean is its area, 0.05 x 0.05 / 2
    # m s, over 1 s: 1.25 mm exactly (the trapezoids integrate a raised cosine on 1 ms
    # exactly)
    inside = (t > 3.0) & (t < 3.05)
    bump = np.where(inside, 0.025 * (1 - np.cos(2 * np.pi * (t - 3.0) / 0.05)), 0.0)
    assert window_mean(t, bump, times).max() == pytest.approx(1.25e-3, rel=1e-9)


def test_the_ground_slopes_with_a_hill_under_both_axles() -> None:
    """On the hill scenario's road (2 m over 120 m at 20 m/s, from the road model), the
    posed road plane passes under every pad's bottom to within the 1 s window's
    shortfall at the hill's crest and foot (4.5 cm), and at the steepest point tilts
    by the slope joining the axles' levels, the pads on it to their closed forms; one
    level under the four wheels (the ground before) left them 6.6 cm off the road there."""
    from models.params import VehicleParams
    from sim.render.scene import window_mean
    from sim.road import BumpRoad

    params = VehicleParams()
    height, length, speed, start = 2.0, 120.0, 20.0, 0.5
    t = np.linspace(0.0, 8.0, 8001)
    road = BumpRoad(params, height=height, length=length, speed=speed, start=start).heights(t)
    times = frame_times(8.0, 30.0)
    poses = frame_poses(t, np.zeros((len(t), 7)), road, times, params=params, speed=speed)
    scene = RenderScene(params, width=64, height=64)
    data = scene.new_data()
    plane, pads = scene.model.geom("road").id, [scene.model.body(n).id for n in NAMES.roads]
    ground = scene.model.body("ground").mocapid[0]

    def gaps(k: int) -> np.ndarray:
        """Each pad's bottom over the posed road plane at frame ``k``, m."""
        scene.set_pose(data, poses, k)
        origin, normal = data.geom_xpos[plane], data.geom_xmat[plane].reshape(3, 3)[:, 2]
        out = []
        for body in pads:
            (px, py, pz), (ox, oy, oz) = data.xpos[body], origin
            under = oz - (normal[0] * (px - ox) + normal[1] * (py - oy)) / normal[2]
            out.append(pz - 0.06 - under)  # the 6 cm pad stands on the road plane
        return np.array(out)

    # A centred 1 s mean of the cosine h/2 (1 - cos(w t)) falls short of it by
    # h/2 (1 - sin(w d) / (w d)) cos(w t), d = 0.5 s: 4.52 cm at the crest and foot.
    w, d = 2 * np.pi * speed / length, 0.5
    shortfall = height / 2 * (1 - np.sin(w * d) / (w * d))
    every = np.array([gaps(k) for k in range(len(times))])
    # 1e-5 measured: the trapezoids on 1 ms, and a frame meeting the crest
    assert np.abs(every).max() == pytest.approx(shortfall, rel=1e-4)
    # Steepest under the front wheels 30 m up (1.5 s in, phase pi / 2): their level is
    # exact there; the rear's, 0.133 s back, falls short by the shortfall times
    # sin(w 0.133 s) = 0.139: 6.3 mm. Both pads stand 6 cm (1 - cos theta) = 0.07 mm
    # higher on the tilted ground: the road plane lies 6 cm under the ground's origin
    # along the ground's own normal.
    k = int(np.argmin(np.abs(times - (start + length / 4 / speed))))
    front, rear = np.asarray(IS_FRONT), params.rear_delay(speed)
    at_k = gaps(k)
    lift = 0.06 * (1 - np.cos(np.arctan(poses.ground_slope[k])))
    np.testing.assert_allclose(at_k[front], lift, atol=2e-7)  # 9e-8 measured: 1 ms trapezoids
    np.testing.assert_allclose(at_k[~front], lift - shortfall * np.sin(w * rear), atol=2e-7)  # 8e-8
    # The tilt joins the axles' levels, each the centred mean h/2 (1 - sinc cos(phase))
    # (9e-8 relative measured; 4.8 % less than the hill's steepest slope pi h / L, the
    # rear's shortfall over the wheelbase), and the ground turns by exactly atan(slope).
    level_front, level_rear = (
        height / 2 * (1 - np.sin(w * d) / (w * d) * np.cos(w * (times[k] - start - delay)))
        for delay in (0.0, rear)
    )
    wheelbase = params.a + params.b
    assert poses.ground_slope[k] == pytest.approx((level_front - level_rear) / wheelbase, rel=1e-6)
    angle = -2 * np.arcsin(data.mocap_quat[ground, 2])
    assert angle == pytest.approx(np.arctan(poses.ground_slope[k]), rel=1e-12)
    # One level under all four wheels, the mean of those two, misses the front pads by
    # 6.6 cm there (about the slope times half the wheelbase, 7.0 cm): the pads below or
    # above the road, where this plane leaves 0.07 mm.
    level = window_mean(t, road.mean(axis=1), times[k : k + 1])[0]
    under = np.interp(times[k], t, road[:, 0])  # the front-left pad's road
    assert under - level == pytest.approx(under - (level_front + level_rear) / 2, abs=1e-6)
    assert under - level > 0.065


def test_frame_times_cover_the_run() -> None:
    np.testing.assert_allclose(frame_times(0.999, 30.0), np.arange(30) / 30.0)
    np.testing.assert_allclose(frame_times(1.0, 10.0), np.arange(11) / 10.0)


def test_layout_and_options_refuse_what_cannot_be_encoded() -> None:
    grid = layout(1280, 540, 3)
    assert (grid.panel_width, grid.panel_height, grid.chart_height) == (425, 360, 180)
    assert grid.panel_x[-1] + grid.panel_width <= 1280
    with pytest.raises(ValueError, match="even"):
        VideoOptions(width=641)
    with pytest.raises(ValueError, match="camera"):
        VideoOptions(camera="drone")
    with pytest.raises(ValueError, match="too small"):
        layout(200, 120, 3)


def test_exaggeration_note_drawn_only_when_scaled(short_run) -> None:
    grid = layout(480, 240, 1)
    runs = [("passive", short_run)]
    plain = FrameComposer(runs, grid, t_end=0.4).compose(0.2).copy()
    noted = FrameComposer(runs, grid, t_end=0.4, exaggerate=5.0).compose(0.2)
    differs = np.any(plain != noted, axis=2)
    rows, cols = np.nonzero(differs)
    assert differs.any()
    # Only the top-right corner of the panel changes.
    assert rows.max() < grid.panel_height // 4 and cols.min() > grid.panel_width // 2
