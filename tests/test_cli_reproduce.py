"""``suspension reproduce --jobs``: a worker's failure reads as the serial run's; Ctrl-C,
SIGTERM and a killed parent leave no half-written file and no process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import sim.reproduce
from helpers import proc_stat
from models.errors import UserError
from sim.runner import SimulationDiverged

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
WORKERS_RUN = ("fuzzy_mr", "linear")
"""A run that ``--jobs 2`` gives the forked worker (tests/test_reproduce.py checks the plan)."""


def test_the_worker_is_given_the_run_that_fails_below() -> None:
    plans = sim.reproduce.plan_runs(list(sim.reproduce.VARIANTS), 2)
    assert WORKERS_RUN in plans[1]


@pytest.mark.parametrize(
    ("error", "code"),
    [
        (SimulationDiverged("the run diverged at t = 0.512 s: check the road input"), 1),
        (UserError("scenario: [road] speed: must be positive"), 2),
    ],
)
def test_a_failing_run_reads_the_same_in_a_worker_as_in_process(
    run_cli, monkeypatch, tmp_path, error, code
) -> None:
    real = sim.reproduce.run_one

    def run_one(base, run):
        if run == WORKERS_RUN:
            raise error
        return real(base, run)

    monkeypatch.setattr(sim.reproduce, "run_one", run_one)
    results = {
        jobs: run_cli("reproduce", "--no-video", "--quiet", "--duration", "1", "--jobs", jobs,
                      "--out", str(tmp_path / f"jobs{jobs}"))
        for jobs in ("1", "2")
    }  # fmt: skip
    for result in results.values():
        assert result.returncode == code
        assert result.stderr == f"suspension: error: {error}\n"
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary left


def test_a_worker_that_dies_is_one_line_and_exit_1(run_cli, monkeypatch, tmp_path) -> None:
    real, test_process = sim.reproduce.run_one, os.getpid()

    def run_one(base, run):
        if run == WORKERS_RUN and os.getpid() != test_process:
            os._exit(9)
        return real(base, run)

    monkeypatch.setattr(sim.reproduce, "run_one", run_one)
    result = run_cli("reproduce", "--no-video", "--quiet", "--duration", "1", "--jobs", "2",
                     "--out", str(tmp_path))  # fmt: skip
    assert result.returncode == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "stopped before finishing its work (exit status 9)" in lines[0]


def test_no_video_removes_an_earlier_runs_video_and_says_so(tmp_path, capsys) -> None:
    """The folder's data is replaced: a video left from an earlier run showed other data."""
    from sim.cli import main
    from sim.render import VIDEO_NAME

    earlier = tmp_path / VIDEO_NAME
    earlier.write_bytes(b"an earlier run's video")
    code = main(["reproduce", "--no-video", "--quiet", "--duration", "1", "--jobs", "1",
                 "--out", str(tmp_path)])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0 and err == "", err
    assert not earlier.exists() and (tmp_path / "passive.npz").is_file()
    assert out.endswith(f"removed the earlier run's {earlier}: it showed the data now replaced\n")


def test_jobs_below_one_is_refused(run_cli, tmp_path) -> None:
    with pytest.raises(SystemExit) as info:
        run_cli("reproduce", "--no-video", "--jobs", "0", "--out", str(tmp_path / "r"))
    assert info.value.code == 2
    assert not (tmp_path / "r").exists()
    with pytest.raises(UserError, match="--jobs 0: use at least 1"):
        sim.reproduce.reproduce(tmp_path / "r", jobs=0)


def _group(pgid: int) -> list[int]:
    """Live processes of process group ``pgid`` (zombies excluded)."""
    members = []
    for entry in Path("/proc").glob("[0-9]*"):
        fields = proc_stat(int(entry.name))
        if fields is not None and int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(entry.name))
    return members


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize(
    ("how", "code"), [("ctrl_c", 130), ("sigterm", 143), ("kill_parent", -signal.SIGKILL)]
)
def test_an_interrupted_reproduce_exits_as_signalled_and_leaves_no_process(
    tmp_path, how, code
) -> None:
    """Signalled while the worker simulates (the parent has written its own run, to a
    temporary file: the output set is renamed at the end): the signal's exit status,
    its one line (Ctrl-C) or nothing (SIGTERM: no traceback from either process), no
    process left, the worker included, and nothing of the run in the folder (a
    killed parent leaves its temporary, removed by the next write of that file). That a
    signalled worker removes the file it was writing is ``tests/test_forked.py``'s."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", "reproduce", "--no-video", "--quiet", "--jobs", "2",
         "--duration", "30", "--out", str(out)],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not (out.is_dir() and any(out.glob(".passive.npz.*.tmp"))):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.01)
        assert len(_group(proc.pid)) == 2  # the command and its worker
        if how == "ctrl_c":
            os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
        else:
            proc.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGKILL)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == code, stderr
    if how != "kill_parent":  # a killed parent writes nothing itself
        assert stderr == {"ctrl_c": "suspension: interrupted\n", "sigterm": ""}[how]
    deadline = time.monotonic() + 10  # a killed parent's worker is told by the kernel
    while _group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _group(proc.pid) == []
    left = sorted(p.name for p in out.iterdir())
    if how == "kill_parent":
        assert left and all(name.startswith(".") and ".tmp" in name for name in left), left
    else:
        assert left == [], left
