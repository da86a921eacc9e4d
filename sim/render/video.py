"""Videos of recorded runs: panels side by side over a strip chart, written as H.264.

Frame layout (``width`` x ``height`` pixels)::

    +-----------+-----------+-----------+
    | passive   | fuzzy     | fuzzy     |   panels: one run each, rendered
    |           | (ideal)   | (MR)      |   off-screen from the same camera
    +-----------+-----------+-----------+
    | body acceleration of every run, cursor at the frame's time |  one third

Every frame is rendered from the recorded trajectories after the simulation
(:mod:`sim.render.scene`); the video is written with ``mediapy`` through the
``ffmpeg`` binary that ``imageio-ffmpeg`` ships, so no system ffmpeg is
needed, and it appears atomically (a temporary file, then a rename).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import UserError
from models.params import VehicleParams
from models.schema import given_path
from sim.outputs import (
    FILE_MODE,
    fsync_directory,
    fsync_file,
    naming_target,
    remove_stale_temporaries,
    temporary_prefix,
)
from sim.progress import Progress
from sim.render import VIDEO_NAME as VIDEO_NAME  # its name, kept here too
from sim.render.gl import make_renderer
from sim.render.overlay import RUN_COLOURS, Clock, Stamp, label_stamp, strip_chart
from sim.render.scene import CAMERAS, RenderScene, frame_poses, frame_times, road_speed
from sim.road import MAX_FEATURE
from sim.runner import Trajectory
from sim.variants import VARIANTS

VARIANT_LABELS = {name: v.short_label for name, v in VARIANTS.items()}
"""Panel label of each variant of :mod:`sim.reproduce`, in panel order."""
_SEPARATOR = 2  # pixels between panels
_MIN_PANEL = (96, 64)  # smallest panel, (width, height) pixels
MAX_FRAME_SIDE = 8192
"""Largest frame width or height, pixels: H.264's largest level (6.2) allows 8192
pixels a side, and every OpenGL 3 driver's offscreen buffer at least that."""


@dataclasses.dataclass(frozen=True)
class VideoOptions:
    """How to render (checked on construction; a bad value is a ``UserError``).

    Attributes:
        width: frame width, pixels, even; ``None``: 1280 for several panels, 960 for one.
        height: frame height, pixels, even; the strip chart takes a third.
        fps: frames per second.
        exaggerate: factor on all vertical motion; 1 shows the physics,
            anything else is written on the video.
        camera: ``chase`` (three-quarter from behind), ``side`` or ``rear``.
    """

    width: int | None = None
    height: int = 540
    fps: float = 30.0
    exaggerate: float = 1.0
    camera: str = "chase"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is None and name == "width":
                continue
            if not isinstance(value, int) or not 64 <= value <= MAX_FRAME_SIDE or value % 2:
                raise UserError(
                    f"{name} must be an even number of pixels from 64 to {MAX_FRAME_SIDE} "
                    f"(the largest frame H.264 and the offscreen buffer take), got {value}"
                )
        if not (math.isfinite(self.fps) and 1.0 <= self.fps <= 240.0):
            raise UserError(f"fps must be between 1 and 240, got {self.fps:g}")
        if not (math.isfinite(self.exaggerate) and 0.0 < self.exaggerate <= 100.0):
            raise UserError(f"exaggerate must be in (0, 100], got {self.exaggerate:g}")
        if self.camera not in CAMERAS:
            raise UserError(f"camera must be one of {', '.join(CAMERAS)}, got {self.camera!r}")

    def frame_size(self, n_panels: int) -> tuple[int, int]:
        """(width, height) of the frame for ``n_panels`` panels, pixels."""
        return (self.width or (1280 if n_panels > 1 else 960)), self.height


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where things go in a frame, pixels (columns from the left, rows from the top).

    Attributes:
        width: frame width.
        height: frame height.
        panel_width: width of each panel.
        panel_height: height of each panel (they share the top rows).
        panel_x: first column of each panel.
        chart_height: rows of the strip chart, under the panels.
    """

    width: int
    height: int
    panel_width: int
    panel_height: int
    panel_x: tuple[int, ...]
    chart_height: int


def layout(width: int, height: int, n_panels: int) -> Layout:
    """Split a frame into ``n_panels`` equal panels over a strip chart a third as tall.

    Raises:
        UserError: the panels would be smaller than 96 x 64 pixels.
    """
    chart = height // 3
    panel_h = height - chart
    panel_w = (width - _SEPARATOR * (n_panels - 1)) // n_panels
    if panel_w < _MIN_PANEL[0] or panel_h < _MIN_PANEL[1]:
        panels = "1 panel" if n_panels == 1 else f"{n_panels} panels"
        raise UserError(
            f"a {width}x{height} frame is too small for {panels} (each would be "
            f"{panel_w}x{panel_h}; at least {_MIN_PANEL[0]}x{_MIN_PANEL[1]}): give a larger "
            "--width or --height"
        )
    xs = tuple(k * (panel_w + _SEPARATOR) for k in range(n_panels))
    return Layout(width, height, panel_w, panel_h, xs, chart)


@dataclasses.dataclass(frozen=True)
class RenderStats:
    """What a render cost.

    Attributes:
        path: the video written.
        frames: number of frames.
        width: frame width, pixels.
        height: frame height, pixels.
        fps: frames per second.
        panels: panels per frame.
        render_ms: mean time per frame drawing the panels (MuJoCo), ms.
        frame_ms: mean time per frame in all (panels, overlays, H.264 encoding), ms.
        total_s: wall time from start to the finished file, s.
    """

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    panels: int
    render_ms: float
    frame_ms: float
    total_s: float

    def summary(self) -> str:
        """One line for the terminal."""
        return (
            f"video: {self.path} ({self.frames} frames, {self.width}x{self.height}, "
            f"{self.fps:g} fps, H.264): {self.frame_ms:.0f} ms per frame "
            f"({self.panels} panel{'s' if self.panels > 1 else ''}, "
            f"{self.render_ms:.0f} ms of it rendering), {self.total_s:.1f} s in all"
        )


def check_video_path(path: str | Path) -> Path:
    """The output path as a ``Path``.

    Raises:
        UserError: it does not end in ``.mp4``, names a folder, or cannot be
            written (a parent is a file, a folder is read-only).
    """
    from sim.outputs import check_output_file

    path = given_path(path, what="video", example="--out renders/run.mp4")
    if path.suffix.lower() != ".mp4":
        raise UserError(f"the video must be an .mp4 file, got {str(path)!r}")
    return check_output_file(path, what="video")


def run_label(traj: Trajectory) -> str:
    """A panel label from a trajectory's ``meta``: ``passive``, ``fuzzy (MR)``, ..."""
    controller = str(traj.meta.get("controller", "run"))
    damper = str(traj.meta.get("damper", ""))
    if controller == "passive" or not damper:
        return controller
    return f"{controller} ({'MR' if damper == 'mr' else damper})"


def comparison_runs(runs: dict[str, Trajectory]) -> list[tuple[str, Trajectory]]:
    """The variants of :mod:`sim.reproduce` as labelled panels, in panel order."""
    ordered = [name for name in VARIANT_LABELS if name in runs]
    ordered += [name for name in runs if name not in VARIANT_LABELS]
    return [(VARIANT_LABELS.get(name, name), runs[name]) for name in ordered]


MAX_POSITION = 2 * MAX_FEATURE
"""Largest magnitude of a coordinate or road height a render accepts, m or rad. A
road rises or falls at most :data:`~sim.road.MAX_FEATURE` (10 m), and the runner
stops a run whose roll or pitch pass 0.5 rad, or whose body or wheels pass 0.5 m from
their static heights over the road (:data:`sim.runner.RUNAWAY_ANGLE`,
:func:`sim.runner.road_relative`), so a finished run stays within 10.5 m: 20
refuses only what no run can record."""
MAX_ACCELERATION = 1e6
"""Largest magnitude of a recorded acceleration a render accepts, m/s^2 or rad/s^2:
a 10 cm bump at 20 m/s peaks at 270 m/s^2 on the wheels, 4 m/s^2 on the body."""
_BOUNDED = {"t": math.inf, "x": MAX_POSITION, "road": MAX_POSITION, "xddot": MAX_ACCELERATION}
"""The arrays a render or the viewer draws, each finite and within its bound; the
others need only their shape and a numeric type (``current`` is NaN outside ``mr``,
``tyre_force`` and ``stop_force`` NaN in a file written before they were recorded)."""


def load_trajectory(path: str | Path) -> Trajectory:
    """A saved trajectory, checked for what rendering reads.

    What :meth:`Trajectory.load` checks (real numbers, the shapes a run writes, a
    strictly increasing ``t``), and for rendering: ``t`` ending after 0 s; what the
    video draws (``t``, ``x``, ``road``, ``xddot``) finite and within
    :data:`MAX_POSITION` or :data:`MAX_ACCELERATION`; the road speed and ``meta``'s
    ``settle``, where given, finite numbers.

    Raises:
        UserError: not a saved trajectory, ``meta_json`` not a JSON object, or
            an array that breaks the rules above (file and array named).
    """
    name = repr(str(path))
    try:
        traj = Trajectory.load(path)
    except ValueError as exc:
        text = str(exc)
        if "pickle" in text:  # numpy's advice to unpickle an untrusted file: never repeat it
            text = f"{name} is not a saved trajectory (not an .npz archive of arrays)"
        raise UserError(text) from None
    for field, bound in _BOUNDED.items():
        array = getattr(traj, field)
        bad = ~np.isfinite(array) | (np.abs(array) > bound)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            at = f"row {index[0]}" + (f", column {index[1]}" if len(index) > 1 else "")
            must = "finite" if math.isinf(bound) else f"finite and at most {bound:g} in magnitude"
            raise UserError(
                f"{name}: array {field!r} holds {float(array[index]):g} at {at}: "
                f"each value must be {must}"
            )
    if not traj.t[-1] > 0:
        raise UserError(f"{name}: array 't' ends at {traj.t[-1]:g} s: a video starts at 0 s")
    speed = traj.road_speed
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise UserError(f"{name}: road_speed must be a positive number of m/s, got {speed:g}")
    settle = traj.meta.get("settle", 0.0)
    if isinstance(settle, bool) or not isinstance(settle, int | float) or not math.isfinite(settle):
        raise UserError(f"{name}: meta_json's settle must be a number of seconds, got {settle!r}")
    return traj


def load_runs(source: str | Path) -> list[tuple[str, Trajectory]]:
    """The runs to render from a path given on the command line.

    Args:
        source: a folder written by ``suspension reproduce`` (its variant
            ``.npz`` files, as a comparison), a saved trajectory (``.npz``), or
            a scenario (``.toml``, simulated first).

    Returns:
        ``(label, trajectory)`` per panel.

    Raises:
        UserError: the path is none of these, or its content is invalid.
    """
    return prepare_runs(source).load()


@dataclasses.dataclass(frozen=True)
class PreparedRuns:
    """Runs read and checked, a scenario's not yet simulated (:func:`prepare_runs`).

    Attributes:
        count: how many runs :attr:`load` returns.
        load: ``(label, trajectory)`` per panel (simulates a scenario).
    """

    count: int
    load: Callable[[], list[tuple[str, Trajectory]]]


def prepare_runs(source: str | Path) -> PreparedRuns:
    """:func:`load_runs` in two halves: every check now, the simulation (if any) later.

    A folder or a saved trajectory is read and checked here; a scenario is
    read and validated here and simulated by :attr:`PreparedRuns.load`, so
    that what else must be checked (a display) can be checked in between.

    Raises:
        UserError: the path is none of those of :func:`load_runs`, or its
            content is invalid.
    """
    path = Path(source)
    if path.is_dir():
        found = {n: path / f"{n}.npz" for n in VARIANT_LABELS if (path / f"{n}.npz").is_file()}
        if not found:
            names = ", ".join(f"{n}.npz" for n in VARIANT_LABELS)
            raise UserError(f"folder {str(path)!r} holds none of {names}")
        runs = comparison_runs({n: load_trajectory(p) for n, p in found.items()})
        return PreparedRuns(len(runs), lambda: runs)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        traj = load_trajectory(path)
        return PreparedRuns(1, lambda: [(run_label(traj), traj)])
    if suffix == ".toml":
        from sim.scenario import Scenario, simulate

        scenario = Scenario.from_toml(path)

        def run() -> list[tuple[str, Trajectory]]:
            simulated = simulate(scenario)
            return [(run_label(simulated), simulated)]

        return PreparedRuns(1, run)
    if not path.exists():
        raise UserError(f"{str(path)!r} not found")
    raise UserError(
        f"cannot render {str(path)!r}: give a trajectory (.npz), a scenario (.toml) "
        "or a folder written by 'suspension reproduce'"
    )


class _Panels:
    """One renderer and scene per distinct vehicle; one ``MjData`` and pose table per run."""

    def __init__(
        self,
        runs: Sequence[Trajectory],
        times: np.ndarray,
        *,
        size: tuple[int, int],
        exaggerate: float,
        camera: str,
    ) -> None:
        width, height = size
        self.camera = camera
        self._scenes: dict[VehicleParams, RenderScene] = {}
        self._renderers: dict[VehicleParams, Any] = {}
        self._jobs = []
        try:
            for traj in runs:
                if traj.params not in self._scenes:
                    scene = RenderScene(traj.params, width=width, height=height)
                    self._scenes[traj.params] = scene
                    self._renderers[traj.params] = make_renderer(
                        scene.model, width=width, height=height
                    )
                scene = self._scenes[traj.params]
                poses = frame_poses(
                    traj.t,
                    traj.x,
                    traj.road,
                    times,
                    params=traj.params,
                    speed=road_speed(traj),
                    exaggerate=exaggerate,
                )
                self._jobs.append((scene, self._renderers[traj.params], scene.new_data(), poses))
        except BaseException:
            self.close()
            raise
        self._buffer = np.empty((height, width, 3), np.uint8)

    def draw(self, k: int, outs: Sequence[np.ndarray]) -> None:
        """Render frame ``k`` of every run into ``outs`` (views of the frame)."""
        for (scene, renderer, data, poses), out in zip(self._jobs, outs, strict=True):
            scene.set_pose(data, poses, k)
            renderer.update_scene(data, camera=self.camera)
            out[:] = renderer.render(out=self._buffer)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


class FrameComposer:
    """Everything in a frame but the rendered panels, drawn once; :meth:`compose` per frame.

    Panel labels (with the run's chart colour), the exaggeration note when
    the motion is scaled, the strip chart with its cursor, and a clock.

    Args:
        runs: ``(label, trajectory)`` per panel.
        grid: the frame layout.
        t_end: time at the end of the video, s.
        exaggerate: the factor on vertical motion (1: no note).
    """

    def __init__(
        self,
        runs: Sequence[tuple[str, Trajectory]],
        grid: Layout,
        *,
        t_end: float,
        exaggerate: float = 1.0,
    ) -> None:
        self.grid = grid
        font = max(min(grid.panel_height / 24.0, 18.0), 9.0)
        self._margin = max(int(font / 2), 4)
        colours = [RUN_COLOURS[k % len(RUN_COLOURS)] for k in range(len(runs))]
        self._labels = [
            label_stamp(label, font_px=font, swatch=colour)
            for (label, _), colour in zip(runs, colours, strict=True)
        ]
        self._note: Stamp | None = None
        if exaggerate != 1.0:
            text = f"vertical motion x{exaggerate:g}"
            self._note = label_stamp(text, font_px=font, box="#8b0000", box_alpha=0.75)
        self.chart = strip_chart(
            [(label, traj.t, traj.body_acc) for label, traj in runs],
            width=grid.width,
            height=grid.chart_height,
            t_end=t_end,
            settle=max(float(traj.meta.get("settle", 0.0)) for _, traj in runs),
            colours=colours,
        )
        self._clock = Clock(font_px=font * 0.85)
        self.frame = np.full((grid.height, grid.width, 3), 30, np.uint8)
        self.panels = [
            self.frame[: grid.panel_height, x : x + grid.panel_width] for x in grid.panel_x
        ]
        self._chart_area = self.frame[grid.panel_height :]

    def compose(self, t: float) -> np.ndarray:
        """Draw the overlays for time ``t``, s, over the panels already in :attr:`panels`.

        Returns:
            :attr:`frame`, shape (height, width, 3), uint8 (reused every call).
        """
        m = self._margin
        for stamp, panel in zip(self._labels, self.panels, strict=True):
            stamp.blend(panel, x=m, y=m)
        if self._note is not None:
            self._note.blend(
                self.panels[-1], x=self.grid.panel_width - self._note.shape[1] - m, y=m
            )
        self.chart.draw(self._chart_area, t)
        clock = self._clock.stamp(t)
        if self.chart.side is not None:  # under the legend, right of the plot
            x, y = self.chart.side + 2 * m, self.grid.chart_height - clock.shape[0] - m
        else:  # top left inside the plot
            x, y = self.chart.column(0.0) + 4, self.chart.rows[0] + 4
        clock.blend(self._chart_area, x=x, y=y)
        return self.frame


def render_video(
    runs: Sequence[tuple[str, Trajectory]],
    path: str | Path,
    options: VideoOptions | None = None,
    *,
    show_progress: bool = False,
) -> RenderStats:
    """Render runs side by side, synchronised, over a strip chart of their body acceleration.

    Args:
        runs: ``(label, trajectory)`` per panel, left to right.
        path: the ``.mp4`` to write (its folder is created).
        options: size, frame rate, exaggeration, camera.
        show_progress: draw a progress bar on stderr.

    Returns:
        The :class:`RenderStats` (per-frame cost, total time).

    Raises:
        ValueError: no runs, a path not ending in ``.mp4``, or a frame too small.
        RenderUnavailable: no OpenGL driver can be loaded (nothing is written).
    """
    import imageio_ffmpeg
    import mediapy

    started = time.perf_counter()
    options = options or VideoOptions()
    path = check_video_path(path)
    if not runs:
        raise ValueError("nothing to render: no runs given")
    grid = layout(*options.frame_size(len(runs)), len(runs))
    t_end = min(float(traj.t[-1]) for _, traj in runs)
    times = frame_times(t_end, options.fps)
    panels = _Panels(
        [traj for _, traj in runs],
        times,
        size=(grid.panel_width, grid.panel_height),
        exaggerate=options.exaggerate,
        camera=options.camera,
    )
    try:
        composer = FrameComposer(runs, grid, t_end=t_end, exaggerate=options.exaggerate)
        progress = Progress(len(times), "video", enabled=show_progress)
        every = max(len(times) // 20, 1)
        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path)
        with naming_target(path):  # an error names the video, never its temporary
            fd, tmp_name = tempfile.mkstemp(
                dir=path.parent, prefix=temporary_prefix(path), suffix=".tmp.mp4"
            )
        os.close(fd)
        tmp = Path(tmp_name)
        render_s = 0.0
        loop_start = time.perf_counter()
        try:
            with mediapy.VideoWriter(
                tmp,
                shape=(grid.height, grid.width),
                fps=options.fps,
                codec="h264",
                crf=22,
                ffmpeg_args=["-preset", "fast", "-movflags", "+faststart"],
            ) as writer:
                for k, t in enumerate(times):
                    tick = time.perf_counter()
                    panels.draw(k, composer.panels)
                    render_s += time.perf_counter() - tick
                    writer.add_image(composer.compose(float(t)))
                    if (k + 1) % every == 0 or k + 1 == len(times):
                        progress.advance(f"frame {k + 1}", count=k + 1 - progress.done)
            loop_s = time.perf_counter() - loop_start  # includes the encoder finishing
            with naming_target(path):
                tmp.chmod(FILE_MODE)  # mkstemp made it private; a video is for sharing
                fsync_file(tmp)  # the encoder (ffmpeg) closed it; its data must be on disk
                os.replace(tmp, path)
            fsync_directory(path.parent)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    finally:
        panels.close()
    n = len(times)
    return RenderStats(
        path=path,
        frames=n,
        width=grid.width,
        height=grid.height,
        fps=options.fps,
        panels=len(runs),
        render_ms=1e3 * render_s / n,
        frame_ms=1e3 * loop_s / n,
        total_s=time.perf_counter() - started,
    )
