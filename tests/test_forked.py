"""sim.forked: values stream back, errors come back as themselves, no worker outlives us."""

from __future__ import annotations

import os
import signal
import time

import pytest

from helpers import proc_stat
from models.errors import UserError
from sim.forked import Forked, RemoteTraceback, WorkerLost, signals_held
from sim.outputs import write_atomic
from sim.runner import SimulationDiverged


def _alive(pid: int) -> bool:
    """A running process (not a zombie awaiting its parent's wait)."""
    stat = proc_stat(pid)
    return stat is not None and stat[0] != "Z"


def test_values_arrive_in_any_order_asked_and_the_files_before_wait(tmp_path) -> None:
    parent = os.getpid()

    def work():
        for i in range(3):
            yield ("run", i), {"square": i * i, "pid": os.getpid()}
        (tmp_path / "after.txt").write_text("written after the last value")

    with Forked(work) as worker:
        assert worker.get(("run", 2))["square"] == 4
        first = worker.get(("run", 0))
        worker.wait()
        assert (tmp_path / "after.txt").exists()
        assert worker.get(("run", 1))["square"] == 1
        with pytest.raises(KeyError, match="without yielding"):
            worker.get(("run", 9))
    assert first["pid"] not in (parent, None)  # it ran in the worker
    assert not _alive(worker.pid)


@pytest.mark.parametrize(
    "error",
    [
        UserError("scenario: [road] speed: must be positive"),
        SimulationDiverged("the run diverged at t = 1.234 s"),
        ZeroDivisionError("division by zero"),
    ],
)
def test_an_error_in_the_worker_is_raised_here_as_itself(error) -> None:
    def work():
        yield "first", 1
        raise error

    with Forked(work) as worker:
        assert worker.get("first") == 1
        with pytest.raises(type(error)) as info:
            worker.wait()
    assert str(info.value) == str(error)  # what the command line prints, unchanged
    assert isinstance(info.value.__cause__, RemoteTraceback)
    assert "raise error" in str(info.value.__cause__)  # the worker's traceback, for a bug


def test_an_exception_that_cannot_be_pickled_still_comes_back_as_one_line() -> None:
    class Local(Exception):  # a local class cannot be pickled
        pass

    def work():
        raise Local("a local failure")
        yield  # a generator

    with Forked(work) as worker, pytest.raises(RuntimeError, match="Local: a local failure"):
        worker.wait()


class NeedsTwo(Exception):
    """Pickles (its args are one message) but cannot be unpickled (__init__ wants two)."""

    def __init__(self, what: str, why: str) -> None:
        super().__init__(f"{what}: {why}")


def test_an_exception_that_cannot_be_unpickled_still_comes_back_as_one_line() -> None:
    def work():
        raise NeedsTwo("a case", "failed")
        yield  # a generator

    with Forked(work) as worker, pytest.raises(RuntimeError, match="NeedsTwo: a case: failed"):
        worker.wait()


def test_a_worker_that_dies_is_reported_not_waited_for() -> None:
    def work():
        yield "first", 1
        os._exit(9)  # before "first" is even sent, perhaps: nothing is promised

    with Forked(work) as worker, pytest.raises(WorkerLost, match="exit status 9"):
        worker.get("second")


def test_closing_stops_the_worker_and_its_half_written_file_is_removed(tmp_path) -> None:
    """SIGTERM becomes SystemExit in the worker, so write_atomic's cleanup runs."""
    target = tmp_path / "big.npz"

    def slow(f) -> None:
        f.write(b"x" * 1000)
        f.flush()
        (tmp_path / "writing").touch()
        time.sleep(60)

    def work():
        yield "started", True
        write_atomic(target, slow, binary=True)

    worker = Forked(work)
    try:
        assert worker.get("started")
        deadline = time.monotonic() + 30
        while not (tmp_path / "writing").exists():
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert list(tmp_path.glob(".big.npz.*.tmp"))  # the partial file exists
    finally:
        start = time.monotonic()
        worker.close()
    assert time.monotonic() - start < 5  # stopped, not waited for
    assert not _alive(worker.pid)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["writing"]


def test_a_signal_held_arrives_when_the_block_ends() -> None:
    """A Ctrl-C inside ``signals_held`` (an import, a fork) is raised after the block,
    not inside it: the block runs to its end."""
    reached = []
    with pytest.raises(KeyboardInterrupt), signals_held():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # a pending SIGINT would have been raised by now
        reached.append("the end of the block")
    assert reached == ["the end of the block"]
