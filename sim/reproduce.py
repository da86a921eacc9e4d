"""``suspension reproduce``: the paper's experiment end to end.

Runs the paper's road (``docs/paper.md``, item 6) in MuJoCo for the passive car, the
fuzzy controller as an ideal force (the paper's idealisation) and the same
controller through the MR damper; runs each again on the linear model as a
cross-check; writes Figures 6-8, ``metrics.json`` and ``metrics.md``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from models.conventions import CORNERS
from models.errors import UserError
from sim.metrics import TrajectoryMetrics, crosscheck, improvement, trajectory_metrics
from sim.outputs import write_json, write_text
from sim.progress import Progress
from sim.runner import Trajectory
from sim.scenario import Scenario, simulate
from sim.variants import VARIANTS, Variant

CROSSCHECK_FLOOR = {"passive": 0.01, "fuzzy_ideal": 0.03, "fuzzy_mr": 0.03}
"""Largest NRMSE (MuJoCo vs linear) each variant may show on any signal."""


def _column(name: str) -> tuple[str, str, float]:
    """``(metric name, table label with unit, display scale)``; lengths shown in mm."""
    info = TrajectoryMetrics.info(name)
    unit, scale = ("mm", 1e3) if info["unit"] == "m" else (info["unit"], 1.0)
    return name, f"{info['label']} [{unit}]", scale


TABLE_METRICS = tuple(
    _column(n)
    for n in ("body_acc_rms", "body_acc_wk_rms", "body_acc_vdv", "pitch_acc_rms", "roll_acc_rms")
)
CORNER_METRICS = tuple(
    _column(n)
    for n in ("susp_defl_rms", "susp_travel_peak", "tyre_defl_rms", "tyre_load_rms", "force_rms")
)


def paper_scenario(*, duration: float = 10.0, settle: float = 2.0) -> Scenario:
    """The paper's experiment: 0.02 m at 13 rad/s, 20 m/s, rear delayed by (a+b)/v."""
    return Scenario(
        name="paper",
        road={"type": "sine", "amplitude": 0.02, "omega": 13.0, "speed": 20.0,
              "antisymmetric": False},
        duration=duration,
        settle=min(settle, duration / 2),
    )  # fmt: skip


def run_variants(
    base: Scenario,
    variants: Mapping[str, Variant] = VARIANTS,
    *,
    progress: Progress | None = None,
) -> tuple[dict[str, Trajectory], dict[str, Trajectory]]:
    """Each variant on MuJoCo and on the linear model.

    Returns:
        ``(mujoco_runs, linear_runs)`` keyed by variant name.
    """
    mujoco_runs, linear_runs = {}, {}
    for name, variant in variants.items():
        scenario = base.replace(name=name, controller=variant.controller, damper=variant.damper)
        for engine, store in (("mujoco", mujoco_runs), ("linear", linear_runs)):
            store[name] = simulate(scenario, engine=engine)
            if progress is not None:
                progress.advance(f"{name} on {engine}")
    return mujoco_runs, linear_runs


def collect_metrics(
    mujoco_runs: Mapping[str, Trajectory],
    linear_runs: Mapping[str, Trajectory],
    *,
    settle: float,
    scenario: Scenario,
) -> dict[str, Any]:
    """The ``metrics.json`` document.

    Returns:
        ``scenario``, ``metric_window_s``, ``variants`` (name -> the metrics of
        :func:`sim.metrics.trajectory_metrics`), ``crosscheck`` (name ->
        signal -> NRMSE of MuJoCo against the linear model over the whole
        run), ``crosscheck_floor`` and ``improvement_vs_passive``.
    """
    variants = {
        name: trajectory_metrics(t, settle=settle).as_dict() for name, t in mujoco_runs.items()
    }
    checks = {
        name: crosscheck(mujoco_runs[name], linear_runs[name], settle=0.0) for name in mujoco_runs
    }
    passive = variants.get("passive")
    return {
        "scenario": scenario.describe(),
        "metric_window_s": [settle, scenario.duration],
        "variants": variants,
        "crosscheck": checks,
        "crosscheck_floor": {name: CROSSCHECK_FLOOR.get(name, 0.03) for name in checks},
        "improvement_vs_passive": {
            name: improvement(m, passive) for name, m in variants.items() if name != "passive"
        }
        if passive
        else {},
    }


def metrics_markdown(doc: Mapping[str, Any]) -> str:
    """``metrics.md``: the same numbers as tables."""
    names = list(doc["variants"])
    lines = [
        "# Paper scenario: metrics",
        "",
        f"Window {doc['metric_window_s'][0]:g}-{doc['metric_window_s'][1]:g} s, MuJoCo engine. "
        "Improvement = (passive - variant) / passive.",
        "",
        "| metric | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, label, scale in TABLE_METRICS:
        cells = [f"{scale * doc['variants'][n][key]:.4g}" for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append(
        "| ISO 2631 comfort | " + " | ".join(doc["variants"][n]["comfort"] for n in names) + " |"
    )
    for key, label, scale in CORNER_METRICS:
        for corner in CORNERS:
            cells = [f"{scale * doc['variants'][n][key][corner]:.4g}" for n in names]
            lines.append(f"| {label} {corner} | " + " | ".join(cells) + " |")
    lines += ["", "## Change from passive", ""]
    others = [n for n in names if n != "passive"]
    lines += ["| metric | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
    imp = doc["improvement_vs_passive"]
    for key, label, _ in TABLE_METRICS:
        lines.append(f"| {label} | " + " | ".join(_pct(imp[n].get(key)) for n in others) + " |")
    for key, label, _ in CORNER_METRICS:
        if not TrajectoryMetrics.info(key)["baseline"]:
            continue
        for corner in CORNERS:
            cells = [_pct(imp[n][key][corner]) for n in others]
            lines.append(f"| {label} {corner} | " + " | ".join(cells) + " |")
    lines += ["", "## Cross-check: MuJoCo against the linear model (NRMSE)", ""]
    signals = list(next(iter(doc["crosscheck"].values())))
    lines += ["| signal | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for signal in signals:
        cells = [f"{doc['crosscheck'][n][signal]:.2e}" for n in names]
        lines.append(f"| {signal} | " + " | ".join(cells) + " |")
    floors = " | ".join(f"{doc['crosscheck_floor'][n]:.0%}" for n in names)
    lines.append(f"| floor | {floors} |")
    return "\n".join(lines) + "\n"


def _pct(value: float | None) -> str:
    if value is None:
        return "n/a"
    return "same" if value == 0.0 else f"{abs(value):.1f} % {'lower' if value > 0 else 'higher'}"


MIN_DURATION = 1.0
"""Shortest ``reproduce`` run, s: its metric window (the second half at least)
must hold a period of the body modes (~1 Hz) and ~500 samples at 1 kHz."""


def check_duration(duration: float) -> None:
    """Refuse a run too short for its metric window.

    Raises:
        UserError: naming the minimum.
    """
    if not duration >= MIN_DURATION:
        raise UserError(
            f"--duration {duration:g} s is too short for the metric window: use at least "
            f"{MIN_DURATION:g} s (the window is the run after the first min(2 s, half))"
        )


def reproduce(
    out_dir: str | Path,
    *,
    duration: float = 10.0,
    settle: float = 2.0,
    show_progress: bool = True,
) -> tuple[dict[str, Any], dict[str, Trajectory]]:
    """Run the paper's experiment and write its figures, metrics and trajectories.

    Args:
        out_dir: output folder (created).
        duration: s.
        settle: metrics window start, s.
        show_progress: draw a progress bar on stderr.

    Returns:
        ``(metrics document, MuJoCo trajectories by variant)``.

    Raises:
        UserError: ``duration`` below :data:`MIN_DURATION`.
    """
    from sim.plots import paper_figures

    check_duration(duration)
    out = Path(out_dir)
    base = paper_scenario(duration=duration, settle=settle)
    progress = Progress(2 * len(VARIANTS) + 1, "reproduce", enabled=show_progress)
    started = time.perf_counter()
    mujoco_runs, linear_runs = run_variants(base, progress=progress)
    doc = collect_metrics(mujoco_runs, linear_runs, settle=base.settle, scenario=base)
    doc["wall_time_s"] = round(time.perf_counter() - started, 3)
    out.mkdir(parents=True, exist_ok=True)
    for name, traj in mujoco_runs.items():
        traj.save(out / f"{name}.npz")
    paper_figures(mujoco_runs, out)
    write_json(out / "metrics.json", doc)
    write_text(out / "metrics.md", metrics_markdown(doc))
    progress.advance("figures and metrics")
    return doc, mujoco_runs


def vs_passive(improvement_pct: float) -> str:
    """An improvement over passive (positive = lower) as ``"72.5 % lower than passive"``."""
    if improvement_pct == 0.0:
        return "same as passive"
    word = "lower" if improvement_pct > 0 else "higher"
    return f"{abs(improvement_pct):.1f} % {word} than passive"


def summary(doc: Mapping[str, Any]) -> str:
    """A few lines for the terminal: comfort and cross-check of each variant."""
    lines = []
    for name, m in doc["variants"].items():
        worst = max(doc["crosscheck"][name].values())
        ok = "ok" if worst <= doc["crosscheck_floor"][name] else "ABOVE FLOOR"
        imp = doc["improvement_vs_passive"].get(name, {}).get("body_acc_rms")
        gain = "" if imp is None else f" ({vs_passive(imp)})"
        lines.append(
            f"{name:<12} body acc RMS {m['body_acc_rms']:.3f} m/s²{gain}, "
            f"Wk {m['body_acc_wk_rms']:.3f} m/s² ({m['comfort']}); "
            f"MuJoCo vs linear worst NRMSE {worst:.1e} [{ok}]"
        )
    return "\n".join(lines)
