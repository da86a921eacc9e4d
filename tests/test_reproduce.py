"""``suspension reproduce``: the paper's experiment, its outputs and the paper's trends."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from models.conventions import CORNERS
from sim.metrics import CROSSCHECK_SIGNALS
from sim.reproduce import CROSSCHECK_FLOOR, ENGINES, VARIANTS, plan_runs, reproduce
from sim.resources import software_versions
from sim.runner import Trajectory


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> tuple[Path, dict]:
    """The command's default on two cores: a forked worker runs part of the simulations."""
    out = tmp_path_factory.mktemp("paper")
    doc, _ = reproduce(out, show_progress=False, jobs=2)
    return out, doc


@pytest.fixture(scope="module")
def reproduced_serially(tmp_path_factory) -> tuple[Path, dict]:
    """``--jobs 1``: every run in this process, in the order of the code before ``--jobs``."""
    out = tmp_path_factory.mktemp("paper_serial")
    doc, _ = reproduce(out, show_progress=False, jobs=1)
    return out, doc


def test_outputs_are_written(reproduced) -> None:
    out, _ = reproduced
    names = {p.name for p in out.iterdir()}
    expected = {
        "fig6_suspension_deflection.png",
        "fig7_tyre_deflection.png",
        "fig8_body_acceleration.png",
        "metrics.json",
        "metrics.md",
        *(f"{name}.npz" for name in VARIANTS),
    }
    assert expected <= names
    assert not [n for n in names if n.startswith(".")]  # no temporary left behind
    assert "| body acc. RMS" in (out / "metrics.md").read_text()


def test_metrics_document_has_the_issue_schema(reproduced) -> None:
    out, _ = reproduced
    doc = json.loads((out / "metrics.json").read_text())
    for name in VARIANTS:
        m = doc["variants"][name]
        for key in ("body_acc_rms", "body_acc_wk_rms", "pitch_acc_rms", "roll_acc_rms"):
            assert isinstance(m[key], float)
        for key in ("susp_defl_rms", "tyre_defl_rms", "tyre_load_rms", "force_rms"):
            assert set(m[key]) == set(CORNERS)
        assert set(doc["crosscheck"][name]) == set(CROSSCHECK_SIGNALS)
    assert set(doc["improvement_vs_passive"]) == {"fuzzy_ideal", "fuzzy_mr"}
    assert doc["software"] == software_versions()  # what the numbers were made with


def test_mujoco_agrees_with_the_linear_model_within_the_floors(reproduced) -> None:
    """Passive <= 1 %, controlled <= 3 % NRMSE on every signal (the issue's floors)."""
    _, doc = reproduced
    for name, errors in doc["crosscheck"].items():
        assert max(errors.values()) <= CROSSCHECK_FLOOR[name], (name, errors)
    assert max(doc["crosscheck"]["passive"].values()) < 5e-4  # measured 1.3e-4


def test_the_papers_trends(reproduced) -> None:
    """Section 5: the fuzzy controller lowers body acceleration and suspension deflection.

    Independent of our code: the direction the paper reports. Its tyre claim
    is not asserted, because it does not hold (docs/results.md).
    """
    _, doc = reproduced
    v = doc["variants"]
    for name in ("fuzzy_ideal", "fuzzy_mr"):
        assert v[name]["body_acc_rms"] < v["passive"]["body_acc_rms"]
        assert v[name]["body_acc_wk_rms"] < v["passive"]["body_acc_wk_rms"]
        for corner in ("FL", "RL"):
            assert v[name]["susp_defl_rms"][corner] < v["passive"]["susp_defl_rms"][corner]
    assert v["passive"]["force_rms"]["FL"] == 0.0
    assert v["passive"]["roll_acc_rms"] < 1e-9  # left = right: no roll


# The reproduce metrics of main just before issue 10's restructuring (10 s, the paper's
# road, MuJoCo). Issue 10 requires them unchanged to 1e-9: the restructuring moved
# code, not arithmetic (measured: bit-identical on the development machine). 1e-9
# relative leaves room for a different CPU's last-bit rounding over 10,000 steps only.
# The Wk-weighted column is the one named fix (issue 9): the ISO 2631 Wk filter built in
# pole-zero form moved it by 7e-5 relative (the old filter was 7.2e-4 off the analogue
# Wk at 0.5 Hz at 1 kHz; tests/test_metrics.py). Before that fix: 0.7382183445685928,
# 0.21151593119984397, 0.6542702972577182. Tyre lift-off and the stops (issue 11) are
# never reached on this road, so they change nothing here.
PINNED = {
    "passive": (1.3616801924707986, 0.738272374379036, 0.0006562060538746954),
    "fuzzy_ideal": (0.3738044821857515, 0.2115294534226891, 0.0021307831736494176),
    "fuzzy_mr": (1.1848500985931842, 0.6543153338380263, 0.002665797738443798),
}


@pytest.mark.parametrize("how", ["reproduced", "reproduced_serially"])
def test_metrics_equal_those_before_the_restructuring(how, request) -> None:
    _, doc = request.getfixturevalue(how)
    for name, (acc, wk, tyre_fl) in PINNED.items():
        m = doc["variants"][name]
        got = (m["body_acc_rms"], m["body_acc_wk_rms"], m["tyre_defl_rms"]["FL"])
        assert got == pytest.approx((acc, wk, tyre_fl), rel=1e-9, abs=0.0), name


def test_summary_says_lower_or_higher(reproduced) -> None:
    """Issue 10: a 72.5 % reduction printed as "+72.5 % vs passive" now reads "lower"."""
    from sim.reproduce import summary, vs_passive

    _, doc = reproduced
    lines = summary(doc).splitlines()
    assert "72.5 % lower than passive" in lines[1] and "+" not in lines[1].split("(")[1]
    assert vs_passive(-3.04) == "3.0 % higher than passive"
    assert vs_passive(0.0) == "same as passive"


def test_the_parallel_run_writes_what_the_serial_run_writes(
    reproduced, reproduced_serially
) -> None:
    """Bit for bit: the metrics (all but the wall time), every saved trajectory, the figures.

    The forked worker runs the same code on the same inputs: nothing may differ,
    not even in the last bit, so there is no tolerance.
    """
    (out, doc), (serial_out, serial_doc) = reproduced, reproduced_serially
    assert {k: v for k, v in doc.items() if k != "wall_time_s"} == {
        k: v for k, v in serial_doc.items() if k != "wall_time_s"
    }
    for name in VARIANTS:
        got, expected = (Trajectory.load(d / f"{name}.npz") for d in (out, serial_out))
        arrays = [f.name for f in dataclasses.fields(Trajectory)]
        arrays = [a for a in arrays if isinstance(getattr(expected, a), np.ndarray)]
        assert {"t", "x", "xddot", "ext", "force", "tyre_force"} <= set(arrays)
        for field in arrays:
            np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), field)
        assert got.meta == expected.meta and got.params == expected.params
    for png in sorted(p.name for p in serial_out.glob("*.png")):
        assert (out / png).read_bytes() == (serial_out / png).read_bytes(), png
    assert (out / "metrics.md").read_text() == (serial_out / "metrics.md").read_text()


@pytest.mark.parametrize("jobs", [1, 2, 3, 6, 50])
def test_every_run_is_planned_once_and_the_figures_wait_on_few(jobs) -> None:
    names = list(VARIANTS)
    plans = plan_runs(names, jobs)
    runs = [run for plan in plans for run in plan]
    assert sorted(runs) == sorted((n, e) for n in names for e in ENGINES)
    assert len(plans) == min(jobs, 2 * len(names))
    if jobs == 1:  # the order of the code before --jobs: each variant on MuJoCo, then linear
        assert runs == [(n, e) for n in names for e in ENGINES]
    else:  # this process draws the figures; the workers run the MuJoCo runs first
        assert plans[0] == [(names[0], "mujoco")]
        for plan in plans[1:]:
            engines = [engine for _, engine in plan]
            assert engines == sorted(engines, key=ENGINES.index)


@pytest.mark.parametrize(("jobs", "failing"), [(1, "metrics"), (2, "metrics"), (2, "adopt")])
def test_a_rerun_that_fails_leaves_the_earlier_run_whole(tmp_path, monkeypatch, jobs, failing):
    """Trajectories, figures and metrics are one output set: a rerun that fails after
    every trajectory and figure is written (here: its metrics) leaves the earlier run's
    files, all of them, and no temporary. With two jobs the worker's trajectories are
    staged in the worker and renamed by the parent with the rest. (A rerun killed half
    way used to leave the new passive.npz beside the old metrics.) Failing as the
    worker's staged files are taken over (they are complete then) leaves none of them."""
    import sim.reproduce as rep

    out = tmp_path / "paper"
    reproduce(out, duration=1.0, show_progress=False, jobs=jobs)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {f"{name}.npz" for name in VARIANTS} <= set(before)

    def fail(*args, **kwargs):
        raise RuntimeError("metrics failed")

    if failing == "metrics":
        monkeypatch.setattr(rep, "collect_metrics", fail)
    else:
        monkeypatch.setattr(rep, "adopt", fail)
    with pytest.raises(RuntimeError, match="metrics failed"):
        reproduce(out, duration=1.5, show_progress=False, jobs=jobs)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
