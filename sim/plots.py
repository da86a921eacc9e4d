"""Figures: the paper's Figures 6-8 and a per-run overview. Functions of trajectories.

Figures are :class:`matplotlib.figure.Figure` objects, never pyplot's: importing
this module changes no global state (no backend switch), so a notebook's
inline plots keep working.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.figure import Figure

from models.conventions import CORNERS, Corner
from sim.outputs import save_figure
from sim.runner import Trajectory
from sim.variants import VARIANTS

CORNER_NAMES = {"FL": "front left", "RL": "rear left", "FR": "front right", "RR": "rear right"}


def _style(name: str) -> dict:
    variant = VARIANTS.get(name)
    if variant is None:
        return {"lw": 1.0, "label": name}
    return {**variant.style, "label": variant.label}


def _corner_figure(
    runs: Mapping[str, Trajectory],
    signal: str,
    corners: Sequence[str],
    *,
    ylabel: str,
    title: str,
    scale: float,
) -> Figure:
    fig = Figure(figsize=(9, 2.8 * len(corners)))
    axes = fig.subplots(len(corners), 1, sharex=True, squeeze=False)[:, 0]
    for ax, corner in zip(axes, corners, strict=True):
        i = Corner[corner]
        for name, traj in runs.items():
            ax.plot(traj.t, scale * getattr(traj, signal)[:, i], **_style(name))
        ax.set_ylabel(ylabel)
        ax.set_title(f"{title}: {CORNER_NAMES[corner]} ({corner})", fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def paper_figures(
    runs: Mapping[str, Trajectory], out_dir: str | Path, *, corners: Sequence[str] = ("FL", "RL")
) -> list[Path]:
    """Figures 6-8 of the paper for the given variants (passive first).

    Figure 6: suspension deflection, Figure 7: tyre deflection, at the
    corners the paper compares (front left and rear left); Figure 8: body
    acceleration at the CG.

    Returns:
        The three PNG paths.
    """
    out = Path(out_dir)
    paths = []
    fig = _corner_figure(
        runs, "ext", corners, ylabel="extension [mm]",
        title="Fig. 6 suspension deflection", scale=1e3,
    )  # fmt: skip
    paths.append(save_figure(fig, out / "fig6_suspension_deflection.png", dpi=120))
    fig = _corner_figure(
        runs, "tyre_defl", corners, ylabel="tyre deflection [mm]",
        title="Fig. 7 tyre deflection", scale=1e3,
    )  # fmt: skip
    paths.append(save_figure(fig, out / "fig7_tyre_deflection.png", dpi=120))
    fig = Figure(figsize=(9, 3.4))
    ax = fig.subplots()
    for name, traj in runs.items():
        ax.plot(traj.t, traj.body_acc, **_style(name))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("body acceleration [m/s²]")
    ax.set_title("Fig. 8 body (CG) vertical acceleration", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    paths.append(save_figure(fig, out / "fig8_body_acceleration.png", dpi=120))
    return paths


def overview_figure(traj: Trajectory, path: str | Path, *, note: str = "") -> Path:
    """One run at a glance: body acceleration, extensions, tyre deflections, forces;
    ``note`` (a run outside its model's validity) is the title's second line, and the
    title is then red."""
    fig = Figure(figsize=(9, 10))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(traj.t, traj.body_acc, lw=1.0)
    axes[0].set_ylabel("body acc. [m/s²]")
    for i, corner in enumerate(CORNERS):
        axes[1].plot(traj.t, 1e3 * traj.ext[:, i], lw=1.0, label=corner)
        axes[2].plot(traj.t, 1e3 * traj.tyre_defl[:, i], lw=1.0, label=corner)
        axes[3].plot(traj.t, traj.force[:, i], lw=1.0, label=corner)
    axes[1].set_ylabel("extension [mm]")
    axes[2].set_ylabel("tyre defl. [mm]")
    axes[3].set_ylabel("damper force [N]")
    axes[3].set_xlabel("time [s]")
    axes[1].legend(ncol=4, fontsize=8)
    meta = traj.meta
    axes[0].set_title(
        f"{meta.get('name', '')}: {meta.get('controller', '?')} / {meta.get('damper', '?')} "
        f"on {meta.get('engine', '?')}" + (f"\n{note}" if note else ""),
        fontsize=10,
    )
    if note:  # the whole title in red: the run is flagged
        axes[0].title.set_color("#b00000")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = save_figure(fig, path, dpi=110)
    return path
