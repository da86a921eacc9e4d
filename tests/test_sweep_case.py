"""Sweeps, one case: its row, bit for bit, and a raising case's failed row."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from models.conventions import CORNERS
from sim.metrics import trajectory_metrics
from sim.resources import software_label
from sim.scenario import simulate
from sim.sweep import (
    load_sweep,
    run_case,
)
from sim.sweep.case import batches, failed_row, run_cases

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.toml"


# --------------------------------------------------------------------------- one case


def _broken(case):
    """The same case with a skyhook gain far too high for its control rate: a valid
    scenario whose run diverges, so the case raises inside :func:`run_case`."""
    scenario = case.scenario.replace(
        controller="skyhook", controller_options={"c_sky": 5e6}, damper="ideal"
    )
    return dataclasses.replace(case, scenario=scenario)


def test_a_row_holds_the_inputs_and_every_metric_flattened_bit_for_bit() -> None:
    case = load_sweep(SMOKE).cases[1]
    row = run_case(case)
    direct = trajectory_metrics(simulate(case.scenario), settle=case.scenario.settle)
    assert row["status"] == "ok" and row["error"] is None and row["wall_s"] > 0
    assert {k: row[k] for k in case.inputs} == dict(case.inputs)
    for key, value in direct.items():
        if isinstance(value, dict):
            for corner in CORNERS:
                assert row[f"{key}_{corner}"] == value[corner], (key, corner)
        else:
            assert row[key] == value, key
    # JSON (the row file) round-trips floats exactly
    assert json.loads(json.dumps(row)) == row


def test_a_raising_case_becomes_a_failed_row_with_its_message() -> None:
    case = load_sweep(SMOKE).cases[0]
    row = run_case(_broken(case))
    assert row["status"] == "failed"
    assert row["error"].startswith("SimulationDiverged: simulation diverged at t =")
    assert "body_acc_wk_rms" not in row


def test_a_batch_of_cases_gives_each_case_its_own_row() -> None:
    # run_cases (one batch_metrics call) against run_case (one simulate each):
    # the same inputs and status, the same error line for a diverging case, and
    # metrics equal to 1e-12 relative (running sums in another order, ~1e-15).
    cases = list(load_sweep(SMOKE).cases[:4])
    cases[2] = _broken(cases[2])
    rows = run_cases(cases)
    assert [r["case_id"] for r in rows] == [c.case_id for c in cases]
    for case, row in zip(cases, rows, strict=True):
        ref = run_case(case)
        assert row.keys() == ref.keys()
        assert row["status"] == ref["status"] and row["error"] == ref["error"]
        for key, value in ref.items():
            if key in ("wall_s", "worker"):
                continue
            if isinstance(value, float):
                assert row[key] == pytest.approx(value, rel=1e-12, abs=1e-300), key
            else:
                assert row[key] == value, key
    assert rows[2]["status"] == "failed" and rows[0]["status"] == "ok"
    assert {r["software"] for r in rows} == {software_label()}  # what made each row
    # A row the client writes for a task its workers lost says nothing of theirs
    assert failed_row(cases[0], "KilledWorker: gone")["software"] is None


@pytest.mark.parametrize(
    ("n", "batch"), [(0, 2), (1, 2), (3, 2), (4, 2), (11, 2), (44, 2), (9, 4), (5, 1)]
)
def test_batches_keep_every_case_in_order_and_end_with_single_cases(n, batch):
    """The tasks of a sweep: every case once, in order; ``batch`` cases a task except
    the last 2-3 batches' worth, one case a task (the workers finish together)."""
    cases = list(range(n))  # batches only cuts the sequence
    tasks = batches(cases, batch)
    assert [c for task in tasks for c in task] == cases
    sizes = [len(task) for task in tasks]
    full = sizes.count(batch) if batch > 1 else 0
    assert sizes == [batch] * full + [1] * (n - full * batch)  # whole batches, then singles
    if batch > 1:  # at least 2 batches' worth of singles, fewer than 3
        assert min(n, 2 * batch) <= n - full * batch < 3 * batch
