"""The sweep's result store: strict row files, rows that are not rows, the folder lock."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from models.errors import UserError
from sim.sweep import ResultStore, failed_row, folder_lock, run_sweep, sweep_from_mapping
from sim.sweep.store import LOCK_NAME

ROOT = Path(__file__).resolve().parents[1]
CLI = (sys.executable, "-m", "sim.cli")
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def tiny():
    """Two passive cases of 0.6 s on the linear engine: ~0.1 s each in-process."""
    return sweep_from_mapping(
        {
            "sweep": {"engine": "linear", "duration": 0.6, "settle": 0.2},
            "grid": {"controller": ["passive"], "road_class": ["B", "C"]},
        }
    )


def _strict(text: str):
    def refuse(token: str):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_a_failed_row_is_strict_json_and_reads_back_as_a_row(tmp_path, tiny) -> None:
    store = ResultStore(tmp_path)
    case = tiny.cases[0]
    path = store.put(failed_row(case, "KilledWorker: gone", wall_s=math.nan))
    row = _strict(path.read_text())
    assert row["wall_s"] is None and row["status"] == "failed"
    assert store.load([case.case_id]) == {case.case_id: row}


@pytest.mark.parametrize("content", ["[]", '{"status": "ok"}', '"ok"', "null", "{}"])
def test_a_row_file_that_parses_but_is_not_a_row_is_recomputed(tmp_path, tiny, content) -> None:
    store = ResultStore(tmp_path)
    first = run_sweep(tiny, tmp_path, workers=0, show_progress=False)
    assert first.ok == 2
    victim = tiny.cases[1].case_id
    store.row_path(victim).write_text(content)
    again = run_sweep(tiny, tmp_path, workers=0, show_progress=False)
    assert (again.ran, again.skipped, again.ok) == (1, 1, 2)
    assert _strict(store.row_path(victim).read_text())["status"] == "ok"


def test_a_folder_where_a_row_file_goes_is_refused_before_any_case_runs(tmp_path, tiny) -> None:
    # Found only when the row was written, it stopped the sweep after its case ran.
    ran = []
    store = ResultStore(tmp_path)
    store.row_path(tiny.cases[1].case_id).mkdir(parents=True)
    with pytest.raises(UserError, match=r"cases': '[0-9a-f]+\.json' in it is a folder, not a file"):
        run_sweep(tiny, tmp_path, workers=0, show_progress=False, case_fn=ran.append)
    assert ran == [] and not store.table_path.exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "cases").write_text("")
    with pytest.raises(UserError, match=r"row folder .*other/cases' exists and is not a folder"):
        run_sweep(tiny, tmp_path / "other", workers=0, show_progress=False)


_HOLDER = """
import sys, time
from sim.sweep import folder_lock
with folder_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_second_sweep_into_a_locked_folder_is_refused_naming_the_pid(tmp_path, tiny) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(tmp_path)], env=ENV, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(UserError, match=f"another sweep \\(PID {holder.pid}\\) is writing"):
            run_sweep(tiny, tmp_path, workers=0, show_progress=False)
        assert not (tmp_path / "cases").exists()  # refused before any case ran
        sweep_file = tmp_path.parent / f"{tmp_path.name}.toml"
        sweep_file.write_text(
            '[sweep]\nengine = "linear"\nduration = 0.6\nsettle = 0.2\n'
            '[grid]\ncontroller = ["passive"]\nroad_class = ["B"]\n'
        )
        result = subprocess.run(
            [*CLI, "sweep", str(sweep_file), "--out", str(tmp_path), "--workers", "0", "--quiet"],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert result.returncode == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and f"PID {holder.pid}" in lines[0], result.stderr
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path, tiny) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    (tmp_path / LOCK_NAME).write_text(dead.stdout)
    report = run_sweep(tiny, tmp_path, workers=0, show_progress=False)
    assert report.ok == 2
    with folder_lock(tmp_path) as path:  # released after the sweep, and ours now
        assert path.read_text().strip() == str(os.getpid())


def test_a_folder_the_lock_made_and_nothing_filled_is_removed(tmp_path) -> None:
    """A sweep that wrote nothing (its scheduler unreachable) leaves no empty folder;
    one that existed before, or that holds a file, stays."""
    new = tmp_path / "new" / "out"
    with pytest.raises(OSError, match="cannot connect"), folder_lock(new):
        raise OSError("cannot connect to the Dask scheduler")
    assert not new.exists() and (tmp_path / "new").is_dir()
    with folder_lock(new):
        (new / "results.parquet").write_text("x")
    assert (new / "results.parquet").exists()
    old = tmp_path / "old"
    old.mkdir()
    with folder_lock(old):
        pass
    assert [p.name for p in old.iterdir()] == [LOCK_NAME]
