"""The league: controllers x road classes, as Markdown and heatmaps."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from models.conventions import CORNERS
from models.errors import UserError
from models.params import VehicleParams
from sim.road import ISO8608_CLASSES
from sim.sweep.grid import INPUT_COLUMNS, ROAD_COLUMNS
from sim.sweep.store import rows_frame


def variant_label(controller: str, damper: str, topology: str = "parallel") -> str:
    """Row name of the league: ``passive``, ``fuzzy (mr)``, ``lqr (ideal)``,
    ``skyhook (mr, replace)`` (topology ``replace``: the damper is the only one)."""
    if damper == "none":
        return controller
    return (
        f"{controller} ({damper})"
        if topology == "parallel"
        else f"{controller} ({damper}, {topology})"
    )


def scored_cases(rows: Sequence[Mapping[str, Any]] | Any):
    """The ``ok`` cases with the league's per-case scores.

    Args:
        rows: result rows (or their DataFrame, as in ``results.parquet``).

    Returns:
        A DataFrame, one row per ``ok`` case: the inputs and ``variant``
        (:func:`variant_label`), ``wk_rms`` (ISO 2631 weighted body
        acceleration RMS, m/s^2), ``improvement_pct`` (``100 (passive -
        variant) / passive`` of ``wk_rms`` against passive on the same road
        case: class, speed, seed and vehicle; NaN where passive is missing),
        ``travel_mm`` (the largest corner's suspension travel peak, mm) and
        ``tyre_pct`` (the largest corner's dynamic tyre load RMS, % of static),
        ``off_road_pct`` and ``stop_pct`` (the largest corner's share of the
        window with the tyre off the road, beyond a stop's free travel, %).
        The baseline is the passive car of the paper (``parallel``) for every
        topology.
    """
    import pandas as pd

    frame = rows if isinstance(rows, pd.DataFrame) else rows_frame(rows)
    if frame.empty:
        return pd.DataFrame(columns=[*INPUT_COLUMNS, "variant", *_SCORES])
    ok = frame[frame["status"] == "ok"].copy()
    if ok.empty:
        return pd.DataFrame(columns=[*frame.columns, "variant", *_SCORES])
    road_keys = [*ROAD_COLUMNS, *(c for c in frame.columns if c in VehicleParams.field_names())]
    if "topology" not in ok:  # rows written before the topology axis
        ok["topology"] = "parallel"
    ok["variant"] = [
        variant_label(c, d, t)
        for c, d, t in zip(ok["controller"], ok["damper"], ok["topology"], strict=True)
    ]
    for score, metric in (("off_road_pct", "tyre_off_road"), ("stop_pct", "stop_contact")):
        columns = [f"{metric}_{c}" for c in CORNERS]
        ok[score] = 1e2 * ok[columns].max(axis=1) if set(columns) <= set(ok) else math.nan
    ok["travel_mm"] = 1e3 * ok[[f"susp_travel_peak_{c}" for c in CORNERS]].max(axis=1)
    ok["tyre_pct"] = 1e2 * ok[[f"tyre_load_rel_rms_{c}" for c in CORNERS]].max(axis=1)
    passive = ok.loc[ok["controller"] == "passive", [*road_keys, "body_acc_wk_rms"]]
    ok = ok.merge(passive.rename(columns={"body_acc_wk_rms": "_passive"}), on=road_keys, how="left")
    ok["wk_rms"] = ok["body_acc_wk_rms"]
    ok["improvement_pct"] = 1e2 * (ok["_passive"] - ok["wk_rms"]) / ok["_passive"]
    return ok.drop(columns="_passive")


_SCORES = ("wk_rms", "improvement_pct", "travel_mm", "tyre_pct", "off_road_pct", "stop_pct")


def league_frame(rows: Sequence[Mapping[str, Any]] | Any):
    """Medians per controller variant and road class over the ``ok`` cases.

    Args:
        rows: result rows (or their DataFrame).

    Returns:
        A DataFrame indexed by (``variant``, ``road_class``) with the medians
        of the scores of :func:`scored_cases` (``wk_rms`` m/s^2,
        ``improvement_pct`` %, ``travel_mm`` mm, ``tyre_pct`` %) and
        ``cases``. Variants are ranked by their median improvement over all
        road cases (:func:`overall_improvement`), best first; classes in ISO order.
    """
    return _ranked_table(scored_cases(rows))


def _ranked_table(scored: Any):
    """:func:`league_frame` of :func:`scored_cases`' frame."""
    table = scored.groupby(["variant", "road_class"]).agg(
        **{k: (k, "median") for k in _SCORES}, cases=("wk_rms", "size")
    )
    if scored.empty:
        return table
    overall = overall_improvement(scored)
    ranking = sorted(overall, key=lambda v: (-_finite_or(overall[v], -math.inf), v))
    classes = [c for c in ISO8608_CLASSES if c in set(scored["road_class"])]
    return table.loc[[(v, c) for v in ranking for c in classes if (v, c) in table.index]]


def overall_improvement(scored: Any) -> dict[str, float]:
    """Median comfort improvement over every road case, per variant, % (of :func:`scored_cases`)."""
    medians = scored.groupby("variant")["improvement_pct"].median()
    return {str(v): float(x) for v, x in medians.items()}


def _finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def _fmt(value: float, spec: str) -> str:
    return "–" if value is None or not math.isfinite(value) else format(value, spec)


def league_markdown(rows: Sequence[Mapping[str, Any]], *, title: str) -> str:
    """The league as Markdown: an overview, then one table per road class.

    Args:
        rows: result rows of one sweep.
        title: the sweep's name (its file).
    """
    frame = rows_frame(rows)
    scored = scored_cases(frame)
    return _markdown(frame, scored, _ranked_table(scored), title=title)


LEAGUE_HEADING = "# Controller league: "
"""How every league document begins (what ``--league-md`` may overwrite)."""


def check_league_target(path: str | Path, *, flag: str = "--league-md") -> None:
    """Refuse to write a league over an existing file that is not a league document.

    ``--league-md`` rewrites its file whole (``--tuning-md`` splices between
    markers), so pointing it at another document by mistake would replace it.

    An empty (or blank) file holds nothing to lose; a byte-order mark before
    the heading is no difference.

    Raises:
        UserError: ``path`` cannot be written (:func:`sim.outputs.check_output_file`),
            or exists, is not blank and does not begin with :data:`LEAGUE_HEADING`.
    """
    from sim.outputs import check_output_file

    path = check_output_file(path, what=f"{flag} file")
    if not path.is_file():
        return
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        text = f.read(64 * 1024)
    if text.strip() and not text.startswith(LEAGUE_HEADING):
        raise UserError(
            f"{flag} {str(path)!r} exists and is not a league table (it does not begin "
            f"{LEAGUE_HEADING.strip()!r}); it would be replaced whole: give a new path"
        )


def software_sets(labels: Iterable[Any]) -> dict[str, int]:
    """The software rows were made with (their ``software`` values: Python, MuJoCo,
    numpy, SciPy) -> how many rows, in label order; rows that do not say (``None`` or
    NaN: written before it was recorded, or lost with their workers) are left out
    (:func:`software_lines` counts them)."""
    return dict(sorted(Counter(v for v in labels if isinstance(v, str)).items()))


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' * (n != 1)}"


def software_lines(labels: Sequence[Any], *, noun: str = "case") -> list[str]:
    """A report's line on what made its rows (a blank line before it; none where no row
    says): one set named, several flagged with their counts, and the rows that do not
    say counted (rows of workers lost with their cases, or of a folder or study begun
    before rows said, then resumed).

    Args:
        labels: each row's :func:`sim.resources.software_label`, or ``None``/NaN.
        noun: what a row is (``"case"``, ``"trial"``).
    """
    sets = software_sets(labels)
    if not sets:
        return []
    silent = len(labels) - sum(sets.values())
    unknown = (
        f"; {_count(silent, noun)} {'does' if silent == 1 else 'do'} not say" if silent else ""
    )
    if len(sets) == 1:
        return ["", f"Made with {next(iter(sets))}{unknown}."]
    listed = "; ".join(f"{label} ({_count(n, noun)})" for label, n in sets.items())
    return [
        "",
        f"**Made with {len(sets)} different software sets**: {listed}{unknown}. Rows of "
        "different releases need not agree to the last digit, and MuJoCo's speed differs "
        "between them.",
    ]


def _markdown(frame: Any, ok: Any, table: Any, *, title: str) -> str:
    """:func:`league_markdown` of the rows' frame, its ``ok`` cases scored
    (:func:`scored_cases`) and their :func:`league_frame` (``table``)."""
    lines = [f"{LEAGUE_HEADING}`{title}`", ""]
    if ok.empty:
        return "\n".join([*lines, f"No completed case among {len(frame)}.", ""])
    variants = list(dict.fromkeys(table.index.get_level_values(0)))
    classes = list(dict.fromkeys(table.index.get_level_values(1)))
    n_failed = len(frame) - len(ok)
    speeds = ", ".join(f"{s:g}" for s in sorted(set(ok["speed"])))
    seeds = ", ".join(str(s) for s in sorted(set(ok["seed"])))
    lines += [
        f"{len(frame)} cases ({len(ok)} ok, {n_failed} failed), engine "
        f"{', '.join(sorted(set(ok['engine'])))}, {_fmt(ok['duration'].max(), 'g')} s each; "
        f"ISO 8608 roads, classes {', '.join(classes)}, speed {speeds} m/s, seeds {seeds}. "
        "Each cell is a median over the road cases of that class.",
        *software_lines(list(frame.get("software", ()))),
        "",
        "## Comfort improvement over passive [%]",
        "",
        "ISO 2631-1 Wk-weighted body acceleration RMS, `100 (passive - controller) / passive`, "
        "each case against passive on the same road; positive is better. Ranked by the median "
        "over all road cases.",
        "",
        "| rank | controller (damper) | " + " | ".join(classes) + " | all |",
        "|---:|---|" + "---:|" * (len(classes) + 1),
    ]
    overall = overall_improvement(ok)
    for rank, variant in enumerate(variants, start=1):
        cells = [
            _fmt(table.loc[(variant, c), "improvement_pct"], "+.1f")
            if (variant, c) in table.index
            else "–"
            for c in classes
        ]
        total = _fmt(overall.get(variant, math.nan), "+.1f")
        lines.append(f"| {rank} | {variant} | " + " | ".join(cells) + f" | {total} |")
    for road_class in classes:
        lines += [
            "",
            f"## Road class {road_class}",
            "",
            "| controller (damper) | Wk RMS [m/s²] | vs passive [%] | susp. travel peak [mm] "
            "| tyre load RMS [% static] | tyre off road [%] | at a stop [%] | cases |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for variant in variants:
            if (variant, road_class) not in table.index:
                continue
            r = table.loc[(variant, road_class)]
            lines.append(
                f"| {variant} | {_fmt(r['wk_rms'], '.3f')} | {_fmt(r['improvement_pct'], '+.1f')} "
                f"| {_fmt(r['travel_mm'], '.1f')} | {_fmt(r['tyre_pct'], '.1f')} "
                f"| {_fmt(r['off_road_pct'], '.1f')} | {_fmt(r['stop_pct'], '.1f')} "
                f"| {int(r['cases'])} |"
            )
    lines += [
        "",
        "Suspension travel: the largest corner's peak extension or compression over the "
        "metric window; tyre load: the largest corner's dynamic tyre load RMS over its "
        "static load; tyre off road and at a stop: the largest corner's share of the "
        "window with its tyre force at zero (a wheel in the air) or its suspension beyond "
        "a stop's free travel. A controller that wins comfort by using more travel or by "
        "unloading the tyres shows it here. On engine `linear` those two shares are where "
        "the analytic model is outside its validity (a tyre that would pull, travel "
        "through a stop): its cells there describe no real car. `(…, replace)` rows: the "
        'controlled damper replaces the passive one (docs/paper.md, "Damper topology"); '
        "every row is compared with the paper's passive car.",
        "",
    ]
    return "\n".join(lines)


def league_figure(rows: Sequence[Mapping[str, Any]], path: str | Path, *, title: str) -> Path:
    """Three heatmaps, variants x road classes: comfort gain, travel, tyre load
    (:func:`league_plot`), saved atomically to ``path`` (PNG); returns ``path``."""
    return _save_plot(league_frame(rows), path, title=title)


def _save_plot(table: Any, path: str | Path, *, title: str) -> Path:
    from sim.outputs import save_figure

    return save_figure(_plot(table, title=title), path, dpi=110)


def league_plot(rows: Sequence[Mapping[str, Any]], *, title: str) -> Any:
    """The league's three heatmaps as a laid-out matplotlib ``Figure``."""
    return _plot(league_frame(rows), title=title)


def _plot(table: Any, *, title: str) -> Any:
    """:func:`league_plot` of the rows' :func:`league_frame` (``table``)."""
    import numpy as np
    from matplotlib.figure import Figure

    variants = list(dict.fromkeys(table.index.get_level_values(0)))
    classes = list(dict.fromkeys(table.index.get_level_values(1)))
    panels = (
        ("improvement_pct", "comfort gain over passive [%]", "RdYlGn", "+.0f"),
        ("travel_mm", "susp. travel peak [mm]", "viridis", ".0f"),
        ("tyre_pct", "tyre load RMS [% static]", "viridis", ".1f"),
    )
    # The cells' labels lie inside the axes: tight_layout need not measure them (a
    # quarter of its time).
    cell = {"ha": "center", "va": "center", "fontsize": 7, "in_layout": False}
    fig = Figure(figsize=(12, 1.2 + 0.38 * max(len(variants), 1)))
    if not variants:  # no case completed: say so (empty heatmaps would only warn)
        fig.text(0.5, 0.5, f"Controller league: {title}: no completed case", ha="center",
                 va="center", fontsize=11)  # fmt: skip
        return fig
    axes = fig.subplots(1, 3, sharey=True, squeeze=False)
    for ax, (column, label, cmap, spec) in zip(axes[0], panels, strict=True):
        grid = np.full((len(variants), len(classes)), np.nan)
        for i, v in enumerate(variants):
            for j, c in enumerate(classes):
                if (v, c) in table.index:
                    grid[i, j] = table.loc[(v, c), column]
        finite = grid[np.isfinite(grid)]
        kwargs: dict[str, Any] = {}
        if column == "improvement_pct" and finite.size:
            span = max(float(np.abs(finite).max()), 1.0)
            kwargs = {"vmin": -span, "vmax": span}
        image = ax.imshow(grid, cmap=cmap, aspect="auto", **kwargs)
        for (i, j), value in np.ndenumerate(grid):
            r, g, b, _ = image.cmap(image.norm(value)) if np.isfinite(value) else (1, 1, 1, 1)
            dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5  # white text on dark cells
            color = "white" if dark else "black"
            ax.text(j, i, _fmt(value, spec), color=color, **cell)
        ax.set_xticks(range(len(classes)), classes)
        ax.set_yticks(range(len(variants)), variants)
        ax.set_xlabel("ISO 8608 road class")
        ax.set_title(label, fontsize=10)
    # 0.11 in from the top at any height (the default, 2 % of the height, met the
    # panels' titles in a tall league)
    height = fig.get_size_inches()[1]
    fig.suptitle(f"Controller league: {title} (medians)", fontsize=11, y=1.0 - 0.11 / height)
    fig.tight_layout()
    return fig


def write_league(
    rows: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    *,
    title: str,
    league_md: str | Path | None = None,
) -> str:
    """Write ``league.md`` and ``league.png`` into ``out_dir`` (and ``league_md``).

    Returns:
        The Markdown text.
    """
    from sim.outputs import write_text

    out_dir = Path(out_dir)
    # The rows scored and ranked once for both (they were scored three times, 25 ms each).
    frame = rows_frame(rows)
    scored = scored_cases(frame)
    table = _ranked_table(scored)
    markdown = _markdown(frame, scored, table, title=title)
    write_text(out_dir / "league.md", markdown)
    if league_md is not None:
        write_text(league_md, markdown)
    _save_plot(table, out_dir / "league.png", title=title)
    return markdown
