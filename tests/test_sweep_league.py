"""Sweeps, the league: medians of per-road improvements over passive."""

from __future__ import annotations

import math

import pytest

from models.conventions import CORNERS
from sim.sweep import (
    league_frame,
)

# --------------------------------------------------------------------------- the league


def _league_row(controller, damper, road_class, seed, wk, travel=0.01, tyre=0.1):
    return {
        "case_id": f"{controller}{damper}{road_class}{seed}",
        "controller": controller,
        "damper": damper,
        "road_class": road_class,
        "speed": 20.0,
        "seed": seed,
        "engine": "linear",
        "duration": 1.0,
        "status": "ok",
        "worker": "host:1",
        "body_acc_wk_rms": wk,
        **{f"susp_travel_peak_{c}": travel * (1 + (c == "RL")) for c in CORNERS},
        **{f"tyre_load_rel_rms_{c}": tyre * (1 + (c == "FR")) for c in CORNERS},
    }


def test_league_takes_the_median_of_per_road_improvements_over_passive() -> None:
    passive = [1.0, 2.0, 4.0]
    fuzzy = [0.9, 1.0, 4.4]  # +10 %, +50 %, -10 % against passive on the same road
    rows = [_league_row("passive", "none", "C", s, w) for s, w in enumerate(passive)]
    rows += [_league_row("fuzzy", "mr", "C", s, w, travel=0.02) for s, w in enumerate(fuzzy)]
    rows.append({**_league_row("fuzzy", "mr", "D", 0, 9.0), "status": "failed"})
    table = league_frame(rows)
    assert list(table.index) == [("fuzzy (mr)", "C"), ("passive", "C")]  # ranked, failed dropped
    fz = table.loc[("fuzzy (mr)", "C")]
    # median of (10, 50, -10) is 10; the improvement of the medians would be 50
    assert fz["improvement_pct"] == pytest.approx(10.0, abs=1e-9)
    assert fz["wk_rms"] == pytest.approx(1.0)
    assert fz["travel_mm"] == pytest.approx(40.0)  # largest corner (RL: twice), in mm
    assert fz["tyre_pct"] == pytest.approx(20.0)  # largest corner (FR: twice), in %
    assert fz["cases"] == 3
    assert table.loc[("passive", "C"), "improvement_pct"] == 0.0


def test_league_names_the_software_its_rows_were_made_with() -> None:
    """One software set is named; rows of several (a cluster of mixed releases) are
    flagged with their counts; rows written before the field say nothing."""
    from sim.sweep.league import league_markdown

    rows = [_league_row("passive", "none", "C", s, 1.0 + s) for s in range(3)]
    assert "Made with" not in league_markdown(rows, title="t")  # rows before the field
    same = [{**r, "software": "Python 3.11.7, MuJoCo 4.2.0"} for r in rows]
    text = league_markdown(same, title="t")
    assert "Made with Python 3.11.7, MuJoCo 4.2.0." in text and "different" not in text
    mixed = [*same[:2], {**same[2], "software": "Python 3.11.7, MuJoCo 3.17.0"}]
    text = league_markdown(mixed, title="t")
    assert "**Made with 2 different software sets**" in text
    assert "MuJoCo 3.17.0 (1 case)" in text and "MuJoCo 4.2.0 (2 cases)" in text
    # A folder begun before rows said, resumed: the silent rows are counted, not
    # folded into the one set that is named
    resumed = [rows[0], *same[1:]]
    text = league_markdown(resumed, title="t")
    assert "Made with Python 3.11.7, MuJoCo 4.2.0; 1 case does not say." in text
    from sim.sweep.store import rows_frame

    columns = list(rows_frame(resumed).columns)  # software beside worker, not after metrics
    assert columns.index("software") < columns.index("body_acc_wk_rms")


def test_the_sweep_summary_warns_of_mixed_software_only() -> None:
    from pathlib import Path

    from sim.sweep.run import SweepReport

    report = SweepReport(out_dir=Path("out"), total=2, ran=2, skipped=0, ok=2, failed=0,
                         workers=2, startup_s=0.5, wall_s=1.0, league_markdown="",
                         software=("a",))  # fmt: skip
    assert "warning" not in report.summary()
    mixed = SweepReport(**{**report.__dict__, "software": ("a", "b")})
    assert mixed.summary().endswith(
        "; warning: the rows were made with 2 different software sets (Python, MuJoCo, "
        "numpy, SciPy: see league.md)"
    )


def test_league_without_passive_has_no_improvement() -> None:
    table = league_frame([_league_row("skyhook", "ideal", "B", 0, 1.0)])
    assert math.isnan(table.loc[("skyhook (ideal)", "B"), "improvement_pct"])


@pytest.mark.parametrize("variants", [4, 41])
def test_league_figure_lays_out_as_with_every_cell_measured(variants) -> None:
    # The cells' labels are left out of tight_layout's measuring (a quarter of the
    # figure's time): they lie inside the axes, so the margins must be those of a
    # layout that measures them, to rounding (measured: equal to 4e-15 of the figure);
    # and the suptitle must clear the panels' titles, in a short league and in a tall
    # one with long labels.
    import itertools

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from sim.sweep.league import league_plot

    kinds = itertools.product(
        ("skyhook", "groundhook", "add", "sh_add", "hybrid", "lqr", "fuzzy"),
        ("ideal", "clipped", "mr"),
        ("parallel", "replace"),
    )
    rows = [_league_row("passive", "none", c, 0, 1.0) for c in "ABCD"]
    for k, (controller, damper, topology) in enumerate(itertools.islice(kinds, variants - 1)):
        for c in "ABCD":
            rows.append(_league_row(controller, damper, c, 0, 1.0 - 0.01 * k) | {
                "case_id": f"{controller}{damper}{topology}{c}", "topology": topology})  # fmt: skip
    fig = league_plot(rows, title="sweeps/a_long_name_for_a_sweep_file.toml")
    renderer = FigureCanvasAgg(fig).get_renderer()
    suptitle = fig._suptitle.get_window_extent(renderer)
    for ax in fig.axes:
        assert suptitle.y0 > ax.title.get_window_extent(renderer).y1
    ours = vars(fig.subplotpars).copy()
    for ax in fig.axes:
        for text in ax.texts:
            text.set_in_layout(True)
    fig.tight_layout()
    theirs = vars(fig.subplotpars)
    for side in ("left", "right", "bottom", "top", "wspace"):  # subplot parameters
        assert ours[side] == pytest.approx(theirs[side], rel=0, abs=1e-12), side
