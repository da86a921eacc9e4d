"""Where the analytic linear model stops describing the car: a study against MuJoCo.

For a range of road amplitudes (a bump of growing height, ISO 8608 classes at
several speeds) the passive car runs on the ``linear`` and the ``mujoco``
engine. The study reports how far the linear model departs (NRMSE of its
body acceleration, suspension extensions and tyre forces against MuJoCo's)
and, from the MuJoCo runs, how often a wheel was off the road and a stop was
touched; the first amplitude at which either happens is where the linear
model's numbers stop describing a car. :func:`validity_study` computes the
numbers, :func:`validity_figure` draws them, :func:`validity_markdown`
writes the section for ``docs/results.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.metrics import nrmse, trajectory_metrics
from sim.scenario import Scenario, simulate

BUMP_HEIGHTS: tuple[float, ...] = (0.0025, 0.005, 0.0075, 0.01, 0.02, 0.03, 0.05, 0.07, 0.10, 0.14)
"""Bump heights of the study, m (0.5 m long, at :data:`BUMP_SPEED`)."""
BUMP_SPEED = 10.0
"""Speed over the bumps, m/s."""
ISO_CLASSES: tuple[str, ...] = ("A", "B", "C", "D", "E")
ISO_SPEEDS: tuple[float, ...] = (10.0, 20.0, 30.0)
"""ISO 8608 classes and speeds of the study, m/s."""


@dataclasses.dataclass(frozen=True)
class ValidityCase:
    """One road of the study: linear against MuJoCo, and MuJoCo's contact shares.

    Attributes:
        road: the scenario's road table.
        amplitude: the amplitude axis: bump height (m) or ISO class index (A = 0).
        nrmse_body_acc: NRMSE of the linear body acceleration against MuJoCo's.
        nrmse_ext: worst corner's NRMSE of the suspension extension.
        nrmse_tyre_force: worst corner's NRMSE of the total tyre force.
        tyre_off_road: worst corner's share of the window with a wheel in the air (MuJoCo).
        stop_contact: worst corner's share touching a stop (MuJoCo).
        linear_tyre_pull: worst corner's share with the linear tyre pulling.
    """

    road: dict[str, Any]
    amplitude: float
    nrmse_body_acc: float
    nrmse_ext: float
    nrmse_tyre_force: float
    tyre_off_road: float
    stop_contact: float
    linear_tyre_pull: float

    @property
    def nrmse_worst(self) -> float:
        """The largest of the three NRMSEs."""
        return max(self.nrmse_body_acc, self.nrmse_ext, self.nrmse_tyre_force)


@dataclasses.dataclass(frozen=True)
class ValidityStudy:
    """The study's numbers.

    Attributes:
        bumps: one case per bump height, in :data:`BUMP_HEIGHTS` order.
        iso: ``{speed: [case per class]}``.
        duration: seconds per run.
        settle: start of the metric window, s.
    """

    bumps: list[ValidityCase]
    iso: dict[float, list[ValidityCase]]
    duration: float
    settle: float

    def first_bump_lift(self) -> float | None:
        """Smallest bump height at which a wheel leaves the road, m (``None``: none did)."""
        return next((c.amplitude for c in self.bumps if c.tyre_off_road > 0), None)

    def first_bump_stop(self) -> float | None:
        """Smallest bump height at which a stop is touched, m."""
        return next((c.amplitude for c in self.bumps if c.stop_contact > 0), None)

    def first_iso(self, speed: float, what: str) -> str | None:
        """First ISO class at ``speed`` with ``what`` (``"tyre_off_road"`` or
        ``"stop_contact"``) above zero."""
        for case in self.iso[speed]:
            if getattr(case, what) > 0:
                return case.road["road_class"]
        return None


def _case(
    road: dict[str, Any], amplitude: float, *, duration: float, settle: float, topology: str
) -> ValidityCase:
    sc = Scenario.from_mapping(
        {
            "road": road,
            "duration": duration,
            "settle": settle,
            "controller": "passive",
            "damper": {"mode": "ideal", "topology": topology},
        }
    )
    lin, mj = simulate(sc, "linear"), simulate(sc, "mujoco")
    w = lin.t >= settle
    m_lin = trajectory_metrics(lin, settle=settle)
    m_mj = trajectory_metrics(mj, settle=settle)

    def worst(name: str) -> float:
        a, b = getattr(lin, name)[w], getattr(mj, name)[w]
        return max(nrmse(a[:, i], b[:, i]) for i in range(a.shape[1]))

    return ValidityCase(
        road=dict(road),
        amplitude=amplitude,
        nrmse_body_acc=nrmse(lin.body_acc[w], mj.body_acc[w]),
        nrmse_ext=worst("ext"),
        nrmse_tyre_force=worst("tyre_force"),
        tyre_off_road=max(m_mj["tyre_off_road"].values()),
        stop_contact=max(m_mj["stop_contact"].values()),
        linear_tyre_pull=max(m_lin["tyre_off_road"].values()),
    )


def validity_study(
    *,
    heights: Sequence[float] = BUMP_HEIGHTS,
    classes: Sequence[str] = ISO_CLASSES,
    speeds: Sequence[float] = ISO_SPEEDS,
    duration: float = 6.0,
    settle: float = 1.0,
    topology: str = "parallel",
) -> ValidityStudy:
    """Run the study (passive car, both engines, every road).

    Args:
        heights: bump heights, m.
        classes: ISO 8608 classes.
        speeds: speeds on the ISO roads, m/s.
        duration: seconds per run (the bump is crossed at 0.5 s).
        settle: start of the metric window, s (ISO runs); the bump runs use
            the whole record (the car is at rest before the bump).
        topology: damper topology of the car.

    Returns:
        The :class:`ValidityStudy`.
    """
    bumps = [
        _case(
            {"type": "bump", "height": h, "length": 0.5, "speed": BUMP_SPEED},
            h,
            duration=min(duration, 3.0),
            settle=0.0,
            topology=topology,
        )
        for h in heights
    ]
    iso = {
        float(v): [
            _case(
                {"type": "iso8608", "road_class": c, "speed": v},
                float(ISO_CLASSES.index(c)),
                duration=duration,
                settle=settle,
                topology=topology,
            )
            for c in classes
        ]
        for v in speeds
    }
    return ValidityStudy(bumps=bumps, iso=iso, duration=duration, settle=settle)


def validity_figure(study: ValidityStudy, path: str | Path) -> Path:
    """Two panels: NRMSE of linear vs MuJoCo against bump height and against ISO class.

    Markers on the MuJoCo curve show where a wheel first lifts (open circle)
    and a stop is first touched (square).
    """
    from matplotlib.figure import Figure

    from sim.outputs import save_figure

    fig = Figure(figsize=(11, 4.2))
    ax_b, ax_i = fig.subplots(1, 2)
    h = [c.amplitude * 100 for c in study.bumps]
    for attr, label in (
        ("nrmse_body_acc", "body acc."),
        ("nrmse_ext", "susp. extension"),
        ("nrmse_tyre_force", "tyre force"),
    ):
        ax_b.plot(h, [100 * getattr(c, attr) for c in study.bumps], marker=".", label=label)
    for value, marker, label in (
        (study.first_bump_lift(), "o", "first wheel lift"),
        (study.first_bump_stop(), "s", "first stop contact"),
    ):
        if value is not None:
            ax_b.axvline(
                value * 100, color="k", ls=":" if marker == "o" else "--", lw=1, label=label
            )
    ax_b.set(
        xlabel="bump height [cm] (0.5 m long, 10 m/s)",
        ylabel="NRMSE linear vs MuJoCo [%]",
        yscale="log",
        title="Bump",
    )
    ax_b.legend(fontsize=8)
    for speed, cases in study.iso.items():
        x = [c.amplitude for c in cases]
        (line,) = ax_i.plot(
            x, [100 * c.nrmse_worst for c in cases], marker=".", label=f"{speed:g} m/s"
        )
        for c in cases:
            if c.tyre_off_road > 0:
                ax_i.plot(
                    c.amplitude, 100 * c.nrmse_worst, "o", mfc="none", color=line.get_color(), ms=9
                )
            if c.stop_contact > 0:
                ax_i.plot(
                    c.amplitude, 100 * c.nrmse_worst, "s", mfc="none", color=line.get_color(), ms=13
                )
    ax_i.set_xticks(range(len(ISO_CLASSES)), ISO_CLASSES)
    ax_i.set(
        xlabel="ISO 8608 class (circle: a wheel lifts; square: a stop is touched)",
        ylabel="worst NRMSE linear vs MuJoCo [%]",
        yscale="log",
        title="ISO 8608 roads",
    )
    ax_i.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def validity_markdown(study: ValidityStudy, *, figure: str = "validity.png") -> str:
    """The ``docs/results.md`` section: headline, tables, the figure."""
    lift, stop = study.first_bump_lift(), study.first_bump_stop()

    def cm(v: float | None) -> str:
        return "none in the range" if v is None else f"{100 * v:g} cm"

    lines = [
        "## Where the linear model stops being a car",
        "",
        "Passive car (`parallel`), the analytic `linear` engine against `mujoco` (tyre "
        "lift-off, bump and rebound stops), `sim.validity.validity_study()`. NRMSE is of "
        "the linear signal against MuJoCo's (the worst of body acceleration, extensions "
        "and tyre forces on the ISO roads); shares are MuJoCo's worst corner; \"linear "
        "tyre pulls\" is the share of the window the linear model's tyre force is "
        "negative. Every number the linear model gives past the first wheel lift is "
        "outside its validity.",
        "",
        f"Bump (0.5 m long, {BUMP_SPEED:g} m/s): a wheel first leaves the road at "
        f"{cm(lift)}, a stop is first touched at {cm(stop)}.",
        "",
        "| bump [cm] | NRMSE body acc. | NRMSE extension | NRMSE tyre force | "
        "wheel off road | stop contact | linear tyre pulls |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {100 * c.amplitude:g} | {c.nrmse_body_acc:.2%} | {c.nrmse_ext:.2%} | "
        f"{c.nrmse_tyre_force:.2%} | {c.tyre_off_road:.1%} | {c.stop_contact:.1%} | "
        f"{c.linear_tyre_pull:.1%} |"
        for c in study.bumps
    ]
    lines += [
        "",
        f"ISO 8608 ({study.duration:g} s, window from {study.settle:g} s):",
        "",
        "| speed [m/s] | class | worst NRMSE | wheel off road | stop contact | linear tyre pulls |",
        "|---|---|---|---|---|---|",
    ]
    for speed, cases in study.iso.items():
        for c in cases:
            lines.append(
                f"| {speed:g} | {c.road['road_class']} | {c.nrmse_worst:.2%} | "
                f"{c.tyre_off_road:.1%} | {c.stop_contact:.1%} | {c.linear_tyre_pull:.1%} |"
            )
    lines += ["", f"![linear against MuJoCo by road amplitude]({figure})", ""]
    return "\n".join(lines)


__all__ = [
    "BUMP_HEIGHTS",
    "ISO_CLASSES",
    "ISO_SPEEDS",
    "ValidityCase",
    "ValidityStudy",
    "validity_figure",
    "validity_markdown",
    "validity_study",
]
