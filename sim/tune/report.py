"""The study's outputs: the trials table, the fronts, the picks and the report.

``DIR/trials.parquet``   one row per trial (:func:`trials_frame`)
``DIR/pareto.png``       every controller's front, passive and default gains as points
``DIR/tuned/<c>.toml``   the pick, a scenario ``[controller]`` table (:func:`load_tuned_controller`)
``DIR/tuning.md``        default against tuned, training against holdout roads, against passive
``DIR/league.md, .png``  the sweep's league on the holdout roads with the tuned rows

The pick of a controller is its feasible trial (peak travel within
``max_travel`` on every training road) of lowest ``comfort`` among those at
equal or better road holding than passive (``road_holding <= 1``); the lowest
trial number wins a tie. No qualifying trial: no pick, said in ``tuning.md``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pydantic

from controllers.registry import CONTROLLER_NAMES
from models.conventions import CORNERS
from models.schema import Schema, read_toml, validate
from sim.metrics import validity_shares
from sim.tune.objective import EvalTask, Scores, damper_of, make_task, score
from sim.tune.schema import Tune

STATES = {"COMPLETE": "complete", "FAIL": "failed", "RUNNING": "running", "WAITING": "waiting"}
ATTRS = ("travel", "constraint", "wk_rms", "tyre_rel", "error", "wall_s", "worker", "software")
_TEXT_ATTRS = ("error", "worker", "software")  # None where absent; the others NaN


# --------------------------------------------------------------------------- the trials


def trials_frame(tune: Tune, storage: Any):
    """Every trial of the file's controllers as a DataFrame.

    Columns: ``controller``, ``number``, ``state`` (``complete``, ``failed``,
    or ``running`` for one in flight when the table was written),
    ``param_<name>`` per search parameter (the space's unit), ``comfort``
    and ``road_holding`` (the objectives, ratios to passive), ``travel``
    (peak suspension travel, m), ``constraint`` (``travel - max_travel``, m),
    ``feasible``, ``pareto`` (on its controller's feasible front),
    ``wk_rms`` (mean Wk RMS, m/s^2), ``tyre_rel`` (mean worst-corner dynamic
    tyre load / static), ``error`` (a failed trial's reason), ``wall_s``,
    ``worker``, ``software`` (:func:`sim.resources.software_label` where the trial
    ran; ``None`` in a trial recorded before it) and ``options`` (the scenario
    ``[controller]`` table, JSON).
    """
    import optuna
    import pandas as pd

    rows = []
    for name in tune.settings.controllers:
        try:
            study = optuna.load_study(study_name=name, storage=storage)
        except KeyError:
            continue
        space = tune.spaces[name]
        for t in study.get_trials(deepcopy=False):
            values = t.values if t.values is not None else [math.nan, math.nan]
            row: dict[str, Any] = {
                "controller": name,
                "number": t.number,
                "state": STATES.get(t.state.name, t.state.name.lower()),
            }
            row |= {f"param_{k}": float(v) for k, v in t.params.items()}
            row |= {"comfort": float(values[0]), "road_holding": float(values[1])}
            row |= {k: t.user_attrs.get(k, None if k in _TEXT_ATTRS else math.nan) for k in ATTRS}
            row["feasible"] = bool(row["state"] == "complete" and row["constraint"] <= 0.0)
            whole = set(t.params) == set(space.names)  # a kill can leave a trial's params partial
            row["options"] = json.dumps(space.table(t.params)) if whole else None
            rows.append(row)
    columns = ["controller", "number", "state"]
    frame = pd.DataFrame.from_records(rows)
    if frame.empty:
        return pd.DataFrame(columns=[*columns, "comfort", "road_holding", "feasible", "pareto"])
    frame["pareto"] = False
    for _, group in frame.groupby("controller"):
        frame.loc[pareto_front(group).index, "pareto"] = True
    params = [c for c in frame.columns if c.startswith("param_")]
    rest = [c for c in frame.columns if c not in columns and c not in params]
    return frame[[*columns, *params, *rest]]


def pareto_front(frame: Any):
    """The feasible complete rows no other feasible row dominates in (comfort, road_holding).

    Dominating: no worse in both objectives and better in one. Sorted by road holding.
    """
    ok = frame[(frame["state"] == "complete") & frame["feasible"]]
    keep = []
    points = ok[["comfort", "road_holding"]].to_numpy()
    for i, (c, r) in enumerate(points):
        dominated = (
            (points[:, 0] <= c) & (points[:, 1] <= r) & ((points[:, 0] < c) | (points[:, 1] < r))
        ).any()
        if not dominated:
            keep.append(i)
    return ok.iloc[keep].sort_values("road_holding")


def pick(frame: Any, controller: str) -> Any:
    """The pick of ``controller`` (module docstring), a row, or ``None``."""
    rows = frame[
        (frame["controller"] == controller)
        & (frame["state"] == "complete")
        & frame["feasible"]
        & (frame["road_holding"] <= 1.0)
    ]
    if rows.empty:
        return None
    return rows.sort_values(["comfort", "number"]).iloc[0]


def write_trials(tune: Tune, out_dir: Path, storage: Any):
    """Write ``DIR/trials.parquet`` atomically; returns the frame."""
    from sim.outputs import write_atomic

    frame = trials_frame(tune, storage)
    write_atomic(
        out_dir / "trials.parquet", lambda f: frame.to_parquet(f, index=False), binary=True
    )
    return frame


# --------------------------------------------------------------------------- the tuned file


class ControllerTable(pydantic.BaseModel):
    """A scenario ``[controller]`` table: ``name`` and the controller's own options."""

    model_config = pydantic.ConfigDict(extra="allow", frozen=True)
    name: str

    @pydantic.field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in CONTROLLER_NAMES:
            raise ValueError(f"must be one of {', '.join(CONTROLLER_NAMES)}")
        return v


class TunedFile(Schema):
    """``DIR/tuned/<controller>.toml``: one ``[controller]`` table."""

    controller: ControllerTable


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise ValueError(f"not a finite number: {value}")
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, Sequence):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def tuned_toml(table: Mapping[str, Any], *, comment: str = "") -> str:
    """A controller table as a TOML file with one ``[controller]`` table."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines.append("[controller]")
    lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def load_tuned_controller(path: str | Path) -> dict[str, Any]:
    """Read a tuned controller file: the scenario ``[controller]`` table it holds.

    A scenario's ``[controller] file = "DIR/tuned/skyhook.toml"`` is replaced
    by this table (``{"name": "skyhook", "c_sky": 3120.5}``).

    Raises:
        UserError: a missing or bad file, an unknown controller, an unknown
            key, or options the controller refuses (one line, the file named).
    """
    from controllers.registry import check_options

    source = f"tuned controller file {str(path)!r}"
    data = read_toml(path, kind="tuned controller")
    model = validate(TunedFile, data, source=source)
    table = model.controller.model_dump()
    check_options(table["name"], {k: v for k, v in table.items() if k != "name"}, source=source)
    return table


# --------------------------------------------------------------------------- everything


def _pct(ratio: float) -> float:
    """A ratio to passive as an improvement, % (positive is better)."""
    return 100.0 * (1.0 - ratio)


def write_outputs(
    tune: Tune,
    out_dir: Path,
    storage: Any,
    references: Mapping[tuple[Any, ...], Mapping[str, Any]],
    runner: Any,
    cache: Any,
    interrupt: Any = None,
) -> dict[str, int | None]:
    """Picks, their evaluations on both road sets, and every output file.

    Returns:
        controller -> picked trial number (``None``: none qualified).
    """
    from sim.outputs import write_text
    from sim.tune.study import evaluate_cached

    frame = write_trials(tune, out_dir, storage)
    picks: dict[str, int | None] = {}
    tasks: list[EvalTask] = []
    tables: dict[str, dict[str, Any]] = {}
    tuned_dir = out_dir / "tuned"
    for name in tune.settings.controllers:
        row = pick(frame, name)
        if row is None:
            picks[name] = None
            (tuned_dir / f"{name}.toml").unlink(missing_ok=True)
            continue
        picks[name] = int(row["number"])
        table = json.loads(row["options"])
        tables[name] = table
        comment = (
            f"{name} tuned by `suspension tune {tune.source}`: trial {picks[name]}, "
            f"comfort {row['comfort']:.4f} and road holding {row['road_holding']:.4f} of passive "
            f"on the training roads, peak travel {1e3 * row['travel']:.1f} mm"
        )
        write_text(tuned_dir / f"{name}.toml", tuned_toml(table, comment=comment))
        for split, roads in (("train", tune.train), ("holdout", tune.holdout)):
            tasks.append(make_task(("tuned", name, split), tune.settings, table, roads))
    evaluations = dict(references) | evaluate_cached(runner, cache, tasks, interrupt=interrupt)
    summary = summarise(tune, evaluations, picks)
    markdown = tuning_markdown(
        tune, summary, picks, tables, frame, note=validity_note(tune, evaluations)
    )
    write_text(out_dir / "tuning.md", markdown)
    pareto_figure(frame, summary, out_dir / "pareto.png", title=tune.source)
    league_rows = holdout_rows(tune, evaluations)
    from sim.sweep import write_league

    write_league(league_rows, out_dir, title=f"{tune.source} (holdout roads, tuned rows)")
    return picks


def summarise(
    tune: Tune, evaluations: Mapping[tuple[Any, ...], Mapping[str, Any]], picks: Mapping[str, Any]
) -> dict[tuple[str, str, str], Scores | None]:
    """Scores of passive, defaults and picks on both road sets: ``(kind, controller, split)``."""
    out: dict[tuple[str, str, str], Scores | None] = {}
    for split in ("train", "holdout"):
        passive = evaluations[("default", "passive", split)]["metrics"]
        for kind in ("default", "tuned"):
            for name in ("passive", *tune.settings.controllers):
                result = evaluations.get((kind, name, split))
                if result is None or result["state"] != "complete":
                    out[(kind, name, split)] = None
                    continue
                out[(kind, name, split)] = score(
                    result["metrics"], passive, max_travel=tune.settings.max_travel
                )
    return out


def holdout_rows(
    tune: Tune, evaluations: Mapping[tuple[Any, ...], Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """Sweep-style result rows on the holdout roads: passive, defaults and ``<c> tuned``."""
    rows = []
    for (kind, name, split), result in evaluations.items():
        if split != "holdout" or result["state"] != "complete":
            continue
        recorded, _, topology = damper_of(name, tune.settings.damper, tune.settings.topology)
        label = f"{name} tuned" if kind == "tuned" else name
        for road, metrics in zip(tune.holdout, result["metrics"], strict=True):
            rows.append(
                {
                    "case_id": f"{kind}-{name}-{road.label}",
                    "controller": label,
                    "damper": recorded,
                    "topology": topology,
                    "road_class": road.road_class,
                    "speed": road.speed,
                    "seed": road.seed,
                    "engine": tune.settings.engine,
                    "duration": tune.settings.duration,
                    "status": "ok",
                    "error": None,
                    # where it ran (None: a result cached before results said)
                    "software": result.get("software"),
                    **metrics,
                }
            )
    return rows


def _cell(s: Scores | None, what: str) -> str:
    if s is None:
        return "–"
    if what == "comfort":
        return f"{_pct(s.comfort):+.1f}"
    if what == "road_holding":
        return f"{_pct(s.road_holding):+.1f}"
    return f"{1e3 * s.travel:.0f}"


def _device_note(settings: Any) -> str:
    return "" if settings.device is None else f" (device `{settings.device}`)"


def validity_note(tune: Tune, evaluations: Mapping[tuple[Any, ...], Mapping[str, Any]]) -> str:
    """A paragraph for ``tuning.md`` where a ``linear`` study left the analytic model's
    validity (a tyre that would pull, travel through a stop) on any road of any
    completed evaluation, naming the worst shares; ``""`` otherwise."""
    if tune.settings.engine != "linear":
        return ""
    worst = {"tyre_off_road": 0.0, "stop_contact": 0.0}
    for result in evaluations.values():
        if result.get("state") != "complete":
            continue
        for metrics in result["metrics"]:
            for metric in worst:
                for corner in CORNERS:
                    value = metrics.get(f"{metric}_{corner}")
                    if value is not None and math.isfinite(value):
                        worst[metric] = max(worst[metric], float(value))
    if not any(worst.values()):
        return ""
    return (
        "**Outside the linear model's validity.** On these roads "
        f"{validity_shares(worst['tyre_off_road'], worst['stop_contact'], up_to=True)} (worst "
        "evaluation and corner): the analytic model's numbers there describe no real car. "
        "Tune on engine `mujoco` or `lumped`, which lift off and hit their stops."
    )


def tuning_markdown(
    tune: Tune,
    summary: Mapping[tuple[str, str, str], Scores | None],
    picks: Mapping[str, int | None],
    tables: Mapping[str, Mapping[str, Any]],
    frame: Any,
    *,
    note: str = "",
) -> str:
    """``tuning.md``: default against tuned, training against holdout roads, against
    passive; ``note`` (:func:`validity_note`) after the opening paragraph."""
    from sim.sweep.league import software_lines

    s = tune.settings
    train = ", ".join(r.label for r in tune.train)
    holdout = ", ".join(r.label for r in tune.holdout)
    lines = [
        f"# Tuned controllers: `{tune.source}`",
        "",
        f"Engine {s.engine}, damper {s.damper} in topology {s.topology}{_device_note(s)} "
        f"(lqr: an ideal actuator; passive: the paper's parallel car), {s.duration:g} s per road "
        f"(metrics over t >= {s.settle:g} s); {len(frame)} trials in all, "
        f"multi-objective TPE (seed {s.seed}, batches of {s.batch}). "
        f"Training roads ({len(tune.train)}): {train}.",
        f"Holdout roads ({len(tune.holdout)}), never seen by the optimiser: {holdout}.",
        *software_lines(list(frame.get("software", ())), noun="trial"),
        "",
        "Every number is against passive on the same roads, positive is better: comfort is "
        "`100 (1 - mean over the roads of Wk RMS / passive's on that road)`, road holding the "
        "same of the worst corner's "
        "dynamic tyre load RMS over static. The pick is the feasible trial (peak travel <= "
        f"{1e3 * s.max_travel:g} mm on every training road) of best comfort at equal or better "
        "road holding than passive on the training roads. The generalisation gap is the tuned "
        "comfort gain on the training roads minus that on the holdout roads (points).",
        "",
        *([note, ""] if note else []),
        "## Comfort gain over passive [%]",
        "",
        "| controller | default, train | tuned, train | default, holdout | tuned, holdout "
        + "| gap [pt] | road holding tuned, holdout [%] | travel tuned, holdout [mm] "
        + "| trials ok/failed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in s.controllers:
        d_tr, t_tr = summary.get(("default", name, "train")), summary.get(("tuned", name, "train"))
        d_ho, t_ho = (
            summary.get(("default", name, "holdout")),
            summary.get(("tuned", name, "holdout")),
        )
        gap = (
            "–"
            if t_tr is None or t_ho is None
            else f"{_pct(t_tr.comfort) - _pct(t_ho.comfort):+.1f}"
        )
        mine = frame[frame["controller"] == name] if len(frame) else frame
        n_ok = int((mine["state"] == "complete").sum()) if len(mine) else 0
        n_failed = int((mine["state"] == "failed").sum()) if len(mine) else 0
        lines.append(
            f"| {name} | {_cell(d_tr, 'comfort')} | {_cell(t_tr, 'comfort')} "
            f"| {_cell(d_ho, 'comfort')} | {_cell(t_ho, 'comfort')} | {gap} "
            f"| {_cell(t_ho, 'road_holding')} | {_cell(t_ho, 'travel')} | {n_ok}/{n_failed} |"
        )
    p_tr, p_ho = (
        summary.get(("default", "passive", "train")),
        summary.get(("default", "passive", "holdout")),
    )
    lines += [
        "",
        "Passive: Wk RMS "
        + (f"{p_tr.wk_rms:.3f} m/s² (train), " if p_tr else "")
        + (f"{p_ho.wk_rms:.3f} m/s² (holdout); " if p_ho else "")
        + (f"peak travel {1e3 * p_tr.travel:.0f} mm (train), " if p_tr else "")
        + (f"{1e3 * p_ho.travel:.0f} mm (holdout)." if p_ho else ""),
        "",
        "## The picks",
        "",
    ]
    for name in s.controllers:
        if picks.get(name) is None:
            lines.append(
                f"- **{name}**: no trial reached passive's road holding within the travel "
                "limit; no pick."
            )
            continue
        d_ho, t_ho = (
            summary.get(("default", name, "holdout")),
            summary.get(("tuned", name, "holdout")),
        )
        options = ", ".join(
            f"`{k} = {_toml_value(v)}`" for k, v in tables[name].items() if k != "name"
        )
        lines.append(f"- **{name}** (trial {picks[name]}, `tuned/{name}.toml`): {options}")
    lines += [
        "",
        "## Road holding and travel on the holdout roads",
        "",
        "| controller | default: comfort / road holding [%] / travel [mm] "
        "| tuned: comfort / road holding [%] / travel [mm] |",
        "|---|---:|---:|",
    ]
    for name in s.controllers:
        cells = []
        for kind in ("default", "tuned"):
            sc = summary.get((kind, name, "holdout"))
            cells.append(
                "–"
                if sc is None
                else f"{_cell(sc, 'comfort')} / {_cell(sc, 'road_holding')} / {_cell(sc, 'travel')}"
            )
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        "The fronts: `pareto.png`; every trial: `trials.parquet`; the league on the holdout "
        "roads with the tuned rows: `league.md`.",
        "",
    ]
    return "\n".join(lines)


def pareto_figure(
    frame: Any, summary: Mapping[tuple[str, str, str], Scores | None], path: Path, *, title: str
) -> Path:
    """Each controller's front (comfort against road holding, training roads), with passive,
    the default gains and the pick as points; one panel per controller. Saved atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.outputs import save_figure

    controllers = list(dict.fromkeys(frame["controller"])) if len(frame) else []
    n = max(len(controllers), 1)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.0 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, controllers, strict=False):
        mine = frame[(frame["controller"] == name) & (frame["state"] == "complete")]
        bad = mine[~mine["feasible"]]
        good = mine[mine["feasible"]]
        ax.scatter(good["road_holding"], good["comfort"], s=8, c="0.7", label="trials")
        ax.scatter(
            bad["road_holding"],
            bad["comfort"],
            s=10,
            c="tab:red",
            marker="x",
            label="travel > limit",
        )
        front = pareto_front(mine)
        ax.plot(front["road_holding"], front["comfort"], "-o", ms=3, c="tab:blue", label="front")
        ax.plot([1.0], [1.0], "ks", ms=6, label="passive")
        d = summary.get(("default", name, "train"))
        if d is not None:
            ax.plot(
                [d.road_holding], [d.comfort], "*", c="tab:orange", ms=11, label="default gains"
            )
        t = summary.get(("tuned", name, "train"))
        if t is not None:
            ax.plot(
                [t.road_holding],
                [t.comfort],
                "o",
                mfc="none",
                mec="tab:green",
                ms=10,
                mew=2,
                label="pick",
            )
        ax.axvline(1.0, c="0.5", lw=0.6, ls=":")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("road holding / passive")
        ax.set_ylabel("comfort (Wk RMS) / passive")
    if controllers:
        axes.flat[0].legend(fontsize=6, loc="best")
    fig.suptitle(f"Pareto fronts on the training roads: {title}", fontsize=11)
    fig.tight_layout()
    try:
        return save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)


__all__ = [
    "load_tuned_controller",
    "pareto_front",
    "pick",
    "trials_frame",
    "tuned_toml",
    "write_outputs",
    "write_trials",
]
