"""``suspension view``: the viewer under a virtual display, and its one line without one."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.render.viewer import KEY_PAUSE, KEY_RESTART, SCREENSHOT_SIZE, _Playback, view
from sim.scenario import Scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = 'duration = 0.5\nsettle = 0.1\n[road]\ntype = "bump"\nstart = 0.1\n'


def _env(**changes: str | None) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}  # view must pick glfw
    for key, value in changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def _virtual_display() -> str:
    """Why no virtual display can be made here, or ``""``."""
    if shutil.which("xvfb-run") is None:
        return "xvfb-run is not installed (.ci/run installs it where it runs as root)"
    probe = subprocess.run(["xvfb-run", "-a", "true"], capture_output=True, timeout=60)
    return "" if probe.returncode == 0 else f"xvfb-run cannot start a server: {probe.stderr!r}"


def test_view_plays_frames_and_writes_the_last_as_a_screenshot(tmp_path):
    reason = _virtual_display()
    if reason:
        pytest.skip(reason)
    traj = simulate(Scenario.from_mapping({"duration": 0.5, "settle": 0.1}))
    run = traj.save(tmp_path / "run.npz")
    shot = tmp_path / "shot.png"
    cmd = [sys.executable, "-m", "sim", "view", str(run), "--frames", "6", "--speed", "4"]
    result = subprocess.run(
        ["xvfb-run", "-a", *cmd, "--screenshot", str(shot)],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert "viewed 6 frames (last: frame 5)" in result.stdout
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape == (SCREENSHOT_SIZE[1], SCREENSHOT_SIZE[0], 3)
    # A drawn scene, not a blank or one-colour buffer (1 colour): sky, ground,
    # road and car give hundreds of distinct colours (about 500 measured) and
    # a wide spread of brightness, and the sky differs from the ground.
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 100
    assert image.std() > 20
    top, bottom = image[: image.shape[0] // 8].mean(axis=(0, 1)), image[-10:].mean(axis=(0, 1))
    assert not np.allclose(top, bottom, atol=10)


_OUTLIVES = """
import sys, threading
from sim.render.video import load_trajectory
from sim.render.viewer import view
traj = load_trajectory(sys.argv[1])
before = set(threading.enumerate())
view(traj, frames=3)
print(sorted(t.name for t in threading.enumerate() if t not in before and t.is_alive()))
"""


def test_view_closes_its_window_before_the_process_exits(tmp_path):
    """``handle.close()`` only asks the viewer's thread to stop; a process exiting
    under it died in GLFW's exit handler (exit 139 or 134, or hung in XCloseDisplay)
    in about a third of the runs here. The command exits 0 every time, and no thread
    of the viewer outlives :func:`view` (the check that fails every time without the
    wait)."""
    reason = _virtual_display()
    if reason:
        pytest.skip(reason)
    traj = simulate(Scenario.from_mapping({"engine": "linear", "duration": 0.3, "settle": 0.1}))
    run = traj.save(tmp_path / "run.npz")
    for _ in range(3):  # each run of the race is a draw
        result = subprocess.run(
            ["xvfb-run", "-a", sys.executable, "-m", "sim", "view", str(run), "--frames", "3"],
            capture_output=True, text=True, timeout=120, env=_env(), cwd=tmp_path,
        )  # fmt: skip
        assert result.returncode == 0, (result.returncode, result.stderr)
        assert result.stdout == "viewed 3 frames (last: frame 2)\n" and result.stderr == ""
    result = subprocess.run(
        ["xvfb-run", "-a", sys.executable, "-c", _OUTLIVES, str(run)],
        capture_output=True, text=True, timeout=120, env=_env(MUJOCO_GL="glfw"), cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, (result.returncode, result.stderr)
    assert result.stdout == "[]\n", result.stdout


def test_view_without_a_display_is_one_line_and_exit_1(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO)
    result = subprocess.run(
        [sys.executable, "-m", "sim", "view", str(scenario), "--frames", "3"],
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(DISPLAY=None, WAYLAND_DISPLAY=None),
    )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0], result.stderr
    assert result.stdout == ""


@pytest.mark.parametrize(
    ("source", "args", "fragment"),
    [
        ("missing.npz", (), "trajectory file '{dir}/missing.npz' not found"),
        ("bad.toml", (), "scenario file '{dir}/bad.toml': duration:"),
        ("s.toml", ("--frames", "0"), "--frames must be at least 1"),
        ("s.toml", ("--screenshot", "a.jpg"), "must be a .png file"),
    ],
    ids=["missing_npz", "bad_toml", "frames_0", "jpg_screenshot"],
)
def test_bad_input_is_exit_2_naming_it_even_without_a_display(
    run_cli, monkeypatch, tmp_path, source, args, fragment
):
    """The input is checked before the display (was exit 1, 'no display', whatever the input)."""
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MUJOCO_GL", "egl")  # restored after: view sets glfw for itself
    (tmp_path / "bad.toml").write_text('duration = "x"\n')
    (tmp_path / "s.toml").write_text(SCENARIO)
    result = run_cli("view", str(tmp_path / source), *args)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("suspension: error: ") and result.stderr.count("\n") == 1
    assert fragment.format(dir=tmp_path) in result.stderr


def test_keys_pause_and_restart():
    playback = _Playback()
    playback.on_key(KEY_PAUSE)
    assert playback.paused
    playback.on_key(KEY_PAUSE)
    assert not playback.paused
    playback.on_key(KEY_RESTART)
    assert playback.restart


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"speed": 0.0}, "speed"), ({"frames": 0}, "frames"), ({"screenshot": "a.jpg"}, ".png")],
)
def test_bad_options_are_refused_before_any_window(kwargs, match):
    traj = simulate(Scenario.from_mapping({"duration": 0.1, "settle": 0.0}))
    with pytest.raises(ValueError, match=match):
        view(traj, **kwargs)
