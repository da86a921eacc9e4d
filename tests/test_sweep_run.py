"""Sweeps on Dask: the store that loses nothing, recovery, interrupts, the command.

The Dask tests share one 2-worker local cluster. Cases use the linear engine
and 1.5 s runs (``sweeps/smoke.toml``) so the whole module stays fast.
"""

from __future__ import annotations

import functools
import gc
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_sweep_case import _broken

from models.conventions import CORNERS
from sim.resources import software_label
from sim.sweep import (
    ResultStore,
    SweepInterrupted,
    dask_client,
    load_sweep,
    run_case,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.toml"
CLI = (sys.executable, "-m", "sim.cli")
SMOKE_CASES = 8  # 2 road classes x (passive + skyhook x 2 dampers + lqr)


# --------------------------------------------------------------------------- on Dask


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def smoke():
    return load_sweep(SMOKE)


def _metric_columns(frame: pd.DataFrame) -> list[str]:
    return [c for c in frame.columns if c.endswith(tuple(CORNERS)) or c.startswith("body_acc")]


def test_sweep_writes_rows_as_they_arrive_and_the_outputs(tmp_path, client, smoke) -> None:
    seen: list[str] = []

    def check(row):
        seen.append(row["case_id"])
        assert (tmp_path / "cases" / f"{row['case_id']}.json").exists()
        table = pd.read_parquet(tmp_path / "results.parquet")
        assert sorted(table["case_id"]) == sorted(seen)  # the table grows with every case

    report = run_sweep(
        smoke, tmp_path, client=client, on_row=check, show_progress=False, table_interval_s=0.0
    )
    assert (report.ran, report.ok, report.failed, report.workers) == (SMOKE_CASES, 8, 0, 2)
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert list(table["case_id"]) == [c.case_id for c in smoke.cases]  # grid order
    assert set(table["status"]) == {"ok"}
    for column in ("controller", "damper", "road_class", "speed", "seed", "wall_s", "error"):
        assert column in table.columns
    assert {"body_acc_wk_rms", "susp_defl_rms_FL", "tyre_load_rms_RR", "comfort"} <= set(
        table.columns
    )
    league = (tmp_path / "league.md").read_text()
    assert "| passive |" in league and "skyhook (mr)" in league and "## Road class C" in league
    assert (tmp_path / "league.png").read_bytes()[:4] == b"\x89PNG"


def test_rerun_skips_completed_cases_and_force_recomputes_bit_identically(
    tmp_path, client, smoke
) -> None:
    first = run_sweep(smoke, tmp_path, client=client, show_progress=False)
    before = pd.read_parquet(tmp_path / "results.parquet")
    ran: list[str] = []
    again = run_sweep(smoke, tmp_path, client=client, show_progress=False, on_row=ran.append)
    assert (first.ran, again.ran, again.skipped, ran) == (SMOKE_CASES, 0, SMOKE_CASES, [])
    (tmp_path / "results.parquet").unlink()  # a rerun rebuilds the table from the row files
    run_sweep(smoke, tmp_path, client=client, show_progress=False)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "results.parquet"), before)

    forced = run_sweep(smoke, tmp_path, client=client, show_progress=False, force=True)
    assert forced.ran == SMOKE_CASES
    after = pd.read_parquet(tmp_path / "results.parquet")
    assert not after["wall_s"].equals(before["wall_s"])  # really recomputed
    pd.testing.assert_frame_equal(
        after[_metric_columns(after)], before[_metric_columns(before)], check_exact=True
    )


def test_in_process_and_on_workers_a_case_gives_the_same_bits(tmp_path, client, smoke) -> None:
    reports = [run_sweep(smoke, tmp_path / "here", workers=0, show_progress=False)]
    reports.append(run_sweep(smoke, tmp_path / "dask", client=client, show_progress=False))
    assert gc.get_freeze_count() == 0  # the sweep froze the imports' objects, then thawed them
    # The workers forked with them frozen, and keep them so (sim.resources.gc_frozen)
    assert all(count > 10_000 for count in client.run(gc.get_freeze_count).values())
    here = pd.read_parquet(tmp_path / "here" / "results.parquet")
    dask = pd.read_parquet(tmp_path / "dask" / "results.parquet")
    assert here["worker"].nunique() == 1 and set(dask["worker"]) != set(here["worker"])
    # Workers forked from this process run its software: one set, named, no warning
    for report, table in zip(reports, (here, dask), strict=True):
        assert report.software == (software_label(),) == tuple(table["software"].unique())
        assert "warning" not in report.summary()
    pd.testing.assert_frame_equal(
        here[_metric_columns(here)], dask[_metric_columns(dask)], check_exact=True
    )


def _raise_for(case, *, victim: str):
    """Test case function: ``victim`` raises inside the simulation, the others run."""
    return run_case(_broken(case) if case.case_id == victim else case)


def test_failed_case_is_recorded_the_others_go_on_and_a_rerun_retries_it(
    tmp_path, client, smoke
) -> None:
    victim = smoke.cases[2].case_id
    report = run_sweep(
        smoke,
        tmp_path,
        client=client,
        show_progress=False,
        case_fn=functools.partial(_raise_for, victim=victim),
    )
    assert (report.ok, report.failed) == (SMOKE_CASES - 1, 1)
    table = pd.read_parquet(tmp_path / "results.parquet").set_index("case_id")
    assert table.loc[victim, "status"] == "failed"
    assert "simulation diverged at t =" in table.loc[victim, "error"]
    assert (table.drop(victim)["status"] == "ok").all()
    assert "(7 ok, 1 failed)" in (tmp_path / "league.md").read_text()

    retried: list[str] = []
    rerun = run_sweep(smoke, tmp_path, client=client, show_progress=False, on_row=retried.append)
    assert [r["case_id"] for r in retried] == [victim]
    assert (rerun.ran, rerun.ok, rerun.failed) == (1, SMOKE_CASES, 0)


def _kill_worker_once(case, *, victim: str, marker: str):
    """Test case function: the first run of ``victim`` kills its worker process mid-case."""
    if case.case_id == victim and not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)
    return run_case(case)


@pytest.mark.parametrize("batch", [1, 2])
def test_a_worker_killed_mid_case_loses_only_that_case_which_dask_retries(
    tmp_path, client, smoke, batch
) -> None:
    # batch=2: the task is a batch of two cases (run_cases), retried as a whole.
    victim = smoke.cases[3].case_id
    marker = tmp_path / "killed"
    pids_before = set(client.run(os.getpid).values())
    report = run_sweep(
        smoke,
        tmp_path / "out",
        client=client,
        show_progress=False,
        case_fn=functools.partial(_kill_worker_once, victim=victim, marker=str(marker)),
        batch=batch,
    )
    assert marker.exists()  # the worker really died
    assert (report.ok, report.failed) == (SMOKE_CASES, 0)
    table = pd.read_parquet(tmp_path / "out" / "results.parquet").set_index("case_id")
    assert table.loc[victim, "status"] == "ok"
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the dead worker
    assert set(client.run(os.getpid).values()) != pids_before


def test_interrupted_sweep_keeps_completed_cases_and_the_rerun_finishes(
    tmp_path, client, smoke
) -> None:
    arrived: list[str] = []

    def interrupt_after_three(row):
        arrived.append(row["case_id"])
        if len(arrived) == 3:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted, match="3 of 8 cases done, kept in"):
        run_sweep(smoke, tmp_path, client=client, show_progress=False, on_row=interrupt_after_three)
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert sorted(table["case_id"]) == sorted(arrived)
    assert sorted(ResultStore(tmp_path).load([c.case_id for c in smoke.cases])) == sorted(arrived)

    rest: list[str] = []
    report = run_sweep(
        smoke,
        tmp_path,
        client=client,
        show_progress=False,
        on_row=lambda r: rest.append(r["case_id"]),
    )
    assert (report.ran, report.skipped, report.ok) == (5, 3, SMOKE_CASES)
    assert sorted(rest + arrived) == sorted(c.case_id for c in smoke.cases)


def test_a_ctrl_c_while_the_cluster_closes_still_interrupts(
    tmp_path, client, smoke, monkeypatch
) -> None:
    # Every row is in when the SIGINT lands, as the sweep's own cluster closes: the
    # sweep still ends interrupted (as every Ctrl-C does), its table written, and the
    # rerun runs nothing and writes the league. Before, it ended as if none had come.
    import contextlib

    from sim.sweep import run as run_module

    @contextlib.contextmanager
    def closing_with_a_ctrl_c(**_: object):
        yield client
        os.kill(os.getpid(), signal.SIGINT)  # the guard records it (deferred on Dask)

    monkeypatch.setattr(run_module, "dask_client", closing_with_a_ctrl_c)
    with pytest.raises(SweepInterrupted, match=f"{SMOKE_CASES} of {SMOKE_CASES} cases done"):
        run_sweep(smoke, tmp_path, workers=2, show_progress=False)
    assert len(pd.read_parquet(tmp_path / "results.parquet")) == SMOKE_CASES
    assert not (tmp_path / "league.md").exists()
    monkeypatch.undo()
    report = run_sweep(smoke, tmp_path, client=client, show_progress=False)
    assert (report.ran, report.skipped) == (0, SMOKE_CASES)
    assert (tmp_path / "league.md").exists()


# --------------------------------------------------------------------------- the command


def test_command_runs_a_sweep_and_writes_the_league_where_asked(tmp_path) -> None:
    league = tmp_path / "docs" / "league.md"
    args = ["sweep", str(SMOKE), "--out", str(tmp_path / "out"), "--workers", "2", "--quiet"]
    result = subprocess.run(
        [*CLI, *args, "--league-md", str(league)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    assert "8 cases: 8 ok, 0 failed; ran 8 (0 already done) on 2 workers" in result.stdout
    assert league.read_text() == (tmp_path / "out" / "league.md").read_text()
    assert len(pd.read_parquet(tmp_path / "out" / "results.parquet")) == SMOKE_CASES


def test_ctrl_c_keeps_completed_cases_and_exits_130_in_one_line(tmp_path) -> None:
    sweep = tmp_path / "long.toml"
    sweep.write_text(
        '[sweep]\nengine = "linear"\nduration = 3.0\nsettle = 0.5\n'
        '[grid]\ncontroller = ["passive", "skyhook", "add"]\ndamper = ["ideal", "mr"]\n'
        'road_class = ["A", "B", "C", "D"]\nseed = [0, 1, 2, 3, 4]\n'  # 100 cases, ~2 s on 2
    )  # workers in the batch's compiled window (its 40 cases before took ~15 s)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "sweep", str(sweep), "--out", str(out), "--workers", "2", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "cases").glob("*.json"))) < 3:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the client and its workers
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    lines = stderr.strip().splitlines()  # one line: no worker prints a traceback
    assert len(lines) == 1 and "cases done, kept in" in lines[0], stderr
    assert "rerun the same command" in lines[0]
    kept = list((out / "cases").glob("*.json"))
    assert 3 <= len(kept) < 100
    assert len(pd.read_parquet(out / "results.parquet")) == len(kept)


def test_a_slow_table_is_rewritten_less_often(tmp_path, smoke, monkeypatch) -> None:
    """A rewrite of the running table that takes d seconds waits TABLE_SHARE * d before
    the next: with every rewrite made 50 ms slow (so at least 1 s apart), the interval
    1 ms, and a row every 0.3 s or more, the 8 rows of a serial sweep get a few running
    tables, each at least that far after the one before, not 8."""
    from sim.sweep import run as sweep_run
    from sim.sweep.store import ResultStore as Store

    writes: list[float] = []
    real = Store.write_table

    def slow(self, rows):
        writes.append(time.perf_counter())
        time.sleep(0.05)
        return real(self, rows)

    monkeypatch.setattr(Store, "write_table", slow)
    run_sweep(smoke, tmp_path, workers=0, show_progress=False, table_interval_s=1e-3,
              on_row=lambda row: time.sleep(0.3))  # fmt: skip
    running = writes[:-1]  # the final table is written whatever the gap
    assert len(writes) < SMOKE_CASES  # not after every row
    assert len(running) >= 2, writes  # gaps to check: 8 rows over 2.4 s or more
    # Each running rewrite waits TABLE_SHARE times the >= 50 ms the one before took.
    gaps = np.diff(running)
    assert (gaps >= sweep_run.TABLE_SHARE * 0.05).all(), gaps
