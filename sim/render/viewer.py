"""The interactive MuJoCo viewer replaying a recorded run (``suspension view``).

The run is shown in the render scene of :mod:`sim.render.scene` (the car
body, spinning wheels, the road sliding under the car), posed frame by frame
from the trajectory as the videos are, in MuJoCo's passive viewer
(``mujoco.viewer.launch_passive``) from the scene's ``chase`` camera (the
viewer's mouse moves it freely). Keys: space pauses and resumes, backspace
restarts from the first frame; the run holds its last frame at the end.

The viewer needs a window: a display and GLFW, so ``suspension view`` runs
with ``MUJOCO_GL=glfw`` (:mod:`sim.cli`). With ``frames`` it plays that many
frames and closes, and a ``screenshot`` is the last frame rendered again
off-screen (``mujoco.Renderer``, the same scene, pose and camera) because the
viewer's handle gives no pixels: how CI checks it under ``xvfb-run``.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import UserError
from sim.outputs import write_atomic
from sim.render.gl import make_renderer
from sim.render.scene import RenderScene, frame_poses, frame_times, road_speed
from sim.runner import Trajectory

SCREENSHOT_SIZE = (960, 540)
"""Width and height of a screenshot, pixels."""
FPS = 30.0
"""Frames per simulated second."""
KEY_PAUSE = 32  # GLFW_KEY_SPACE
KEY_RESTART = 259  # GLFW_KEY_BACKSPACE
_OPEN_TIMEOUT = 60.0  # s: the viewer's window must be up by then
_CLOSE_TIMEOUT = 10.0  # s: its last frame and its window's destruction take ~0.1 s


class NoDisplay(RuntimeError):
    """No window can be opened (no display, or GLFW cannot use it); one line."""


@dataclasses.dataclass(frozen=True)
class ViewStats:
    """What a viewing showed.

    Attributes:
        frames: frames shown.
        last_frame: index of the last one in the run's frames.
        screenshot: the PNG written, or ``None``.
    """

    frames: int
    last_frame: int
    screenshot: Path | None


def check_display() -> None:
    """Refuse early where no window can be opened.

    Raises:
        NoDisplay: neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` is set, or GLFW
            cannot start on it.
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise NoDisplay(
            "no display: the viewer needs a window (set DISPLAY, or run under xvfb-run); "
            "'suspension render' writes a video without one"
        )
    import glfw

    glfw.ERROR_REPORTING = "ignore"  # a failure is reported below, as one line
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = glfw.init()
    if not ok:
        raise NoDisplay(
            f"no display: GLFW cannot open a window on {os.environ.get('DISPLAY') or 'Wayland'}"
        )


def check_options(*, speed: float, frames: int | None, screenshot: str | Path | None) -> None:
    """Refuse what :func:`view` cannot play (before any window).

    Raises:
        UserError: a non-positive speed or frame count, or a screenshot path
            not ending in ``.png``.
    """
    if not speed > 0:
        raise UserError(f"--speed must be positive, got {speed}")
    if frames is not None and frames < 1:
        raise UserError(f"--frames must be at least 1, got {frames}")
    if screenshot is not None and Path(screenshot).suffix.lower() != ".png":
        raise UserError(f"the screenshot must be a .png file, got {str(screenshot)!r}")


class _Playback:
    """Pause and restart flags, set by the viewer's key callback (its thread)."""

    def __init__(self) -> None:
        self.paused = False
        self.restart = False

    def on_key(self, key: int) -> None:
        if key == KEY_PAUSE:
            self.paused = not self.paused
        elif key == KEY_RESTART:
            self.restart = True


def _launch(model: Any, data: Any, key_callback: Any) -> tuple[Any, list[threading.Thread]]:
    """``launch_passive``, but failing instead of waiting forever when the window cannot open
    (its window thread dies and the handle never comes).

    Returns:
        The viewer's handle and the threads it started (its window's, which
        :func:`_close` waits for).
    """
    import mujoco.viewer

    before = set(threading.enumerate())
    out: dict[str, Any] = {}

    def target() -> None:
        try:
            out["handle"] = mujoco.viewer.launch_passive(
                model, data, key_callback=key_callback, show_left_ui=False, show_right_ui=False
            )
        except Exception as exc:  # the window's own failure, reported as one line
            out["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(_OPEN_TIMEOUT)
    if "handle" in out:
        started = [t for t in threading.enumerate() if t not in before and t is not thread]
        return out["handle"], started
    reason = out.get("error", f"no window after {_OPEN_TIMEOUT:g} s")
    raise NoDisplay(f"no display: the MuJoCo viewer could not open a window ({reason})")


def _close(handle: Any, threads: list[threading.Thread]) -> None:
    """Close the viewer and wait until its window is gone.

    ``handle.close()`` only asks the viewer's thread (a daemon) to stop: it
    still draws its last frame, then destroys its window and context. A
    process that exits meanwhile runs GLFW's ``atexit`` ``glfwTerminate``
    under that thread (a ``GLXBadDrawable`` in its swap, then a segmentation
    fault or a deadlock in ``XCloseDisplay``), and frees the model it draws;
    so the thread is joined here, for at most :data:`_CLOSE_TIMEOUT`.
    """
    handle.close()
    deadline = time.monotonic() + _CLOSE_TIMEOUT
    for thread in threads:
        thread.join(max(0.0, deadline - time.monotonic()))


def view(
    traj: Trajectory,
    *,
    speed: float = 1.0,
    frames: int | None = None,
    screenshot: str | Path | None = None,
    camera: str = "chase",
) -> ViewStats:
    """Replay ``traj`` in the interactive viewer.

    Args:
        traj: the run.
        speed: playback speed, simulated seconds per wall second.
        frames: play this many frames (at :data:`FPS`) and close; ``None``:
            until the window is closed.
        screenshot: write the last frame shown here (PNG, :data:`SCREENSHOT_SIZE`).
        camera: the scene camera the viewer starts from.

    Returns:
        The :class:`ViewStats`.

    Raises:
        ValueError: a non-positive speed or frame count, or a screenshot path
            not ending in ``.png``.
        NoDisplay: no window can be opened.
        RenderUnavailable: the screenshot cannot be rendered.
    """
    check_options(speed=speed, frames=frames, screenshot=screenshot)
    check_display()
    import mujoco

    width, height = SCREENSHOT_SIZE
    scene = RenderScene(traj.params, width=width, height=height)
    times = frame_times(float(traj.t[-1]), FPS)
    poses = frame_poses(
        traj.t, traj.x, traj.road, times, params=traj.params, speed=road_speed(traj)
    )
    data = scene.new_data()
    scene.set_pose(data, poses, 0)
    playback = _Playback()
    handle, window_threads = _launch(scene.model, data, playback.on_key)
    shown, k, last = 0, 0, 0
    period = 1.0 / (FPS * speed)
    try:
        with handle.lock():
            handle.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            handle.cam.fixedcamid = scene.model.camera(camera).id
        due = time.perf_counter()
        while handle.is_running() and (frames is None or shown < frames):
            if playback.restart:
                playback.restart, k = False, 0
            with handle.lock():
                scene.set_pose(data, poses, k)
            handle.sync()
            shown, last = shown + 1, k
            if not playback.paused and k < len(times) - 1:
                k += 1
            due += period
            time.sleep(max(0.0, due - time.perf_counter()))
    finally:
        _close(handle, window_threads)
    path = None
    if screenshot is not None:
        path = write_screenshot(scene, poses, last, screenshot, camera=camera)
    return ViewStats(frames=shown, last_frame=last, screenshot=path)


def write_screenshot(
    scene: RenderScene, poses: Any, k: int, path: str | Path, *, camera: str
) -> Path:
    """Frame ``k`` rendered off-screen from ``camera``, written as a PNG (atomically)."""
    from PIL import Image

    width, height = SCREENSHOT_SIZE
    data = scene.new_data()
    scene.set_pose(data, poses, k)
    renderer = make_renderer(scene.model, width=width, height=height)
    try:
        renderer.update_scene(data, camera=camera)
        pixels = np.array(renderer.render())
    finally:
        renderer.close()
    image = Image.fromarray(pixels)
    return write_atomic(path, lambda f: image.save(f, format="PNG"), binary=True)
