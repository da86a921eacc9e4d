"""Interrupts of a running sweep: Ctrl-C at any moment, a lost scheduler, imports done early.

Each test runs the command in a subprocess, as a user would, on the linear
engine with short cases; the module stays under ~60 s on two cores.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI = (sys.executable, "-m", "sim.cli")
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
# 200 linear cases (passive ignores the damper): 2.6 s of cases on 2 workers since
# they run in the batch's compiled window, where 40 took 5.6 s before it (1.3 s
# after), so that a Ctrl-C after the 7th row and 0.2 s more lands about 2 s before
# the sweep would end, never after its last row.
LONG = (
    '[sweep]\nengine = "linear"\nduration = 2.0\nsettle = 0.5\n'
    '[grid]\ncontroller = ["passive", "skyhook", "add"]\ndamper = ["ideal", "mr"]\n'
    'road_class = ["A", "B", "C", "D"]\nseed = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\n'
)
N_CASES = 200


def _rows(out: Path) -> int:
    return len(list((out / "cases").glob("*.json"))) if (out / "cases").exists() else 0


def _sweep(sweep: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, "sweep", str(sweep), "--out", str(out), "--quiet", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=ENV,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


# (rows to wait for, then seconds more): while the cluster starts (the folder
# exists: the sweep began), as the first rows arrive, and mid-sweep, so that
# the SIGINT lands in different code each time.
MOMENTS = [(0, 0.0), (1, 0.0), (2, 0.03), (4, 0.11), (7, 0.2)]


def test_ctrl_c_at_any_moment_exits_130_and_keeps_every_finished_row(tmp_path) -> None:
    sweep = tmp_path / "long.toml"
    sweep.write_text(LONG)
    for i, (rows, extra_s) in enumerate(MOMENTS):
        out = tmp_path / f"out{i}"
        proc = _sweep(sweep, out, "--workers", "2")
        try:
            deadline = time.monotonic() + 60
            while _rows(out) < rows or not out.exists():
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
                time.sleep(0.01)
            time.sleep(extra_s)
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the client and its workers
            _, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        where = f"SIGINT after {rows} rows + {extra_s} s"
        assert proc.returncode == 130, f"{where}: {stderr}"
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and "interrupted" in lines[0], f"{where}: {stderr}"
        kept = _rows(out)
        assert kept < N_CASES, where
        if (out / "results.parquet").exists():
            assert len(pd.read_parquet(out / "results.parquet")) == kept, where
        else:
            assert kept == 0, where


_PROBE = """
import sys
from sim.sweep import run_sweep, sweep_from_mapping
from sim.sweep.case import run_case
seen = []
def probe(case):
    seen.append(all(m in sys.modules for m in ("pandas", "pyarrow.parquet")))
    return run_case(case)
sweep = sweep_from_mapping({"sweep": {"engine": "linear", "duration": 0.6, "settle": 0.2},
                            "grid": {"controller": ["passive"], "road_class": ["B"]}})
run_sweep(sweep, sys.argv[1], workers=0, show_progress=False, case_fn=probe)
print(seen)
"""


def test_the_table_writer_is_imported_before_the_first_case_runs(tmp_path) -> None:
    result = subprocess.run(
        [sys.executable, "-c", _PROBE, str(tmp_path)],
        env=ENV,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[True]"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(
    shutil.which("dask", path=str(Path(sys.executable).parent)) is None,
    reason="the dask command is not installed",
)
def test_a_lost_scheduler_is_one_line_and_counts_only_finished_cases(tmp_path) -> None:
    dask = str(Path(sys.executable).parent / "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    quiet = subprocess.DEVNULL
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"],
        env=ENV,
        stdout=quiet,
        stderr=quiet,
    )
    worker = subprocess.Popen(
        [dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
        env=ENV,
        stdout=quiet,
        stderr=quiet,
        cwd=ROOT,
    )
    sweep = tmp_path / "long.toml"
    sweep.write_text(LONG)
    out = tmp_path / "out"
    proc = None
    try:
        proc = _sweep(sweep, out, "--scheduler", address)
        deadline = time.monotonic() + 60
        while _rows(out) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
            time.sleep(0.02)
        scheduler.kill()
        _, stderr = proc.communicate(timeout=60)
    finally:
        for p in (proc, worker, scheduler):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert proc.returncode == 1, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "scheduler" in lines[0], stderr
    # Done means ok: a batch the lost scheduler cancelled may be kept as failed rows
    # (retried by the rerun), never counted as done.
    ok = sum(
        json.loads(p.read_text()).get("status") == "ok" for p in (out / "cases").glob("*.json")
    )
    assert f"{ok} of {N_CASES} cases done" in lines[0]
    assert len(pd.read_parquet(out / "results.parquet")) == _rows(out)


def _interrupt_that_python_drops() -> None:
    """Ctrl-C delivered inside a garbage-collector callback, where Python prints
    "Exception ignored" and drops the KeyboardInterrupt (distributed has such a
    callback: this is how the issue's 1-in-8 SIGINTs were lost)."""

    def callback(phase, info):
        del info
        if phase == "start":
            gc.callbacks.remove(callback)
            os.kill(os.getpid(), signal.SIGINT)
            sum(range(1000))  # the handler runs here, inside the callback

    gc.callbacks.append(callback)
    gc.collect()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("workers", [0, 2])
def test_an_interrupt_python_drops_still_stops_the_sweep(tmp_path, workers) -> None:
    """Before the fix the sweep ran to the end (DID NOT RAISE), as in the issue."""
    from sim.sweep import SweepInterrupted, run_sweep, sweep_from_mapping

    sweep = sweep_from_mapping(
        {
            "sweep": {"engine": "linear", "duration": 0.6, "settle": 0.2},
            "grid": {"controller": ["passive"], "road_class": ["A", "B", "C", "D"]},
        }
    )
    arrived: list[str] = []

    def on_row(row):
        arrived.append(row["case_id"])
        if len(arrived) == 1:
            _interrupt_that_python_drops()

    with pytest.raises(SweepInterrupted, match="cases done, kept in"):
        run_sweep(
            sweep,
            tmp_path,
            workers=workers,
            show_progress=False,
            on_row=on_row,
            table_interval_s=0.0,
        )
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert sorted(table["case_id"]) == sorted(arrived)
