"""Off-screen rendered videos of recorded runs (after the simulation, never inside it).

* :mod:`sim.render.gl`: ``MUJOCO_GL`` chosen before ``mujoco`` is imported,
  :class:`RenderUnavailable` when no driver can be loaded. Light: importing
  this package imports neither ``mujoco`` nor ``matplotlib``.
* :mod:`sim.render.scene`: a render-only model built from the physics MJCF
  (spinning wheels, a road moving under the car) posed from a trajectory.
* :mod:`sim.render.overlay`: panel labels, the strip chart and its cursor.
* :mod:`sim.render.video`: panels side by side over the strip chart, written
  as H.264 with the ``ffmpeg`` of ``imageio-ffmpeg``.

Importing the package chooses ``MUJOCO_GL`` if ``mujoco`` is not imported yet
(see :mod:`sim.render.gl`); the heavy names below are imported on first use.
"""

from __future__ import annotations

from typing import Any

from sim.render.gl import RenderUnavailable, select_backend

select_backend()  # MUJOCO_GL (default egl) before anything below imports mujoco

VIDEO_NAME = "passive_vs_fuzzy.mp4"
"""File name of the comparison video ``suspension reproduce`` writes (here, not in
:mod:`sim.render.video`: ``reproduce --no-video`` needs it without the renderer)."""

__all__ = [
    "VIDEO_NAME",
    "PreparedRuns",
    "RenderStats",
    "RenderUnavailable",
    "VideoOptions",
    "check_video_path",
    "comparison_runs",
    "load_runs",
    "prepare_runs",
    "render_video",
    "select_backend",
]

_LAZY = {
    "RenderStats": "sim.render.video",
    "VideoOptions": "sim.render.video",
    "check_video_path": "sim.render.video",
    "comparison_runs": "sim.render.video",
    "load_runs": "sim.render.video",
    "PreparedRuns": "sim.render.video",
    "prepare_runs": "sim.render.video",
    "render_video": "sim.render.video",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sim.render' has no attribute {name!r}")
