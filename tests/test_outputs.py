"""Atomic outputs: strict JSON, temporaries cleaned on SIGTERM and on the next run, fsync."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sim.outputs as outputs
from models.errors import UserError
from sim.outputs import (
    check_output_file,
    check_output_folder,
    json_text,
    output_set,
    remove_stale_temporaries,
    write_json,
    write_text,
)

ROOT = Path(__file__).resolve().parents[1]


def _strict_loads(text: str):
    """json.loads that refuses NaN/Infinity tokens, as RFC 8259 parsers do."""

    def refuse(token: str):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_json_outputs_are_strict_with_null_for_nan_and_infinity(tmp_path) -> None:
    data = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": {"FL": np.float64("nan")}}
    path = write_json(tmp_path / "m.json", data)
    assert _strict_loads(path.read_text()) == {"a": None, "b": [None, None, 1.5], "c": {"FL": None}}
    assert _strict_loads(json_text({"x": 2.0})) == {"x": 2.0}


def test_stale_temporaries_of_dead_processes_are_removed_on_the_next_write(tmp_path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".metrics.json.{dead_pid}.abc123.tmp"
    live = tmp_path / f".metrics.json.{os.getpid()}.xyz.tmp"  # ours, in use
    foreign = tmp_path / ".metrics.json.tmp"  # not our naming: never touched
    other = tmp_path / f".other.json.{dead_pid}.abc.tmp"  # another file's
    for p in (stale, live, foreign, other):
        p.write_text("partial")
    write_text(tmp_path / "metrics.json", "{}\n")
    assert not stale.exists()
    assert live.exists() and foreign.exists() and other.exists()
    assert remove_stale_temporaries(tmp_path / "other.json") == [other]


def test_write_atomic_fsyncs_the_folder_after_the_rename(tmp_path, monkeypatch) -> None:
    calls: list[tuple[str, object]] = []
    real_replace, real_fsync_dir = os.replace, outputs.fsync_directory
    monkeypatch.setattr(
        outputs.os, "replace", lambda a, b: (calls.append(("replace", b)), real_replace(a, b))[1]
    )
    monkeypatch.setattr(
        outputs,
        "fsync_directory",
        lambda d: (calls.append(("fsync_dir", Path(d))), real_fsync_dir(d))[1],
    )
    write_text(tmp_path / "x.txt", "hello")
    assert calls == [("replace", tmp_path / "x.txt"), ("fsync_dir", tmp_path)]


def test_a_tight_laid_out_figure_is_drawn_once_and_saved_the_same(tmp_path, monkeypatch) -> None:
    # tight_layout() leaves a placeholder layout engine, for which savefig would draw
    # the figure once more before rendering it; save_figure drops it. The pixels are
    # those of matplotlib's own save, which draws twice.
    from matplotlib.figure import Figure
    from PIL import Image

    from sim.outputs import save_figure

    def figure() -> Figure:
        fig = Figure(figsize=(4, 3))
        ax = fig.subplots()
        ax.imshow(np.arange(12.0).reshape(3, 4))
        ax.set_title("a title")
        ax.set_xlabel("a label")
        fig.tight_layout()
        return fig

    reference = figure()
    reference.savefig(tmp_path / "reference.png", dpi=80)
    draws = []
    real_draw = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, r: (draws.append(r), real_draw(self, r))[1])
    save_figure(figure(), tmp_path / "saved.png", dpi=80)
    assert len(draws) == 1
    a, b = (np.asarray(Image.open(tmp_path / f"{n}.png")) for n in ("reference", "saved"))
    assert np.array_equal(a, b)


_WRITER = """
import sys, time
from sim.outputs import terminate_as_exit, write_atomic
terminate_as_exit()
def slow(f):
    f.write(b"x" * 1000)
    f.flush()
    print("writing", flush=True)
    time.sleep(30)
write_atomic(sys.argv[1], slow, binary=True)
"""


def test_sigterm_removes_the_temporary_file_being_written(tmp_path) -> None:
    target = tmp_path / "trajectory.npz"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(target)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert proc.stdout.readline().strip() == "writing"
        assert list(tmp_path.glob(".trajectory.npz.*.tmp"))  # the partial file exists
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: "", "path is empty"),
        (lambda d: (d / "f").write_text("x") and d / "f", "exists and is not a folder"),
        (lambda d: (d / "f").write_text("x") and d / "f" / "sub", "is a file, not a folder"),
        (
            lambda d: (d / "o" / "metrics.json").mkdir(parents=True) or d / "o",
            "'metrics.json' in it is a folder",
        ),
    ],
)
def test_bad_output_folders_are_refused_in_one_line(tmp_path, make, message) -> None:
    with pytest.raises(UserError, match=message):
        check_output_folder(make(tmp_path), files=("metrics.json",))


def test_bad_output_files_are_refused(tmp_path) -> None:
    with pytest.raises(UserError, match="is a folder"):
        check_output_file(tmp_path)
    with pytest.raises(UserError, match="path is empty"):
        check_output_file("")
    assert check_output_file(tmp_path / "new" / "results.md") == tmp_path / "new" / "results.md"
    assert not (tmp_path / "new").exists()


def _old_set(folder: Path) -> dict[str, bytes]:
    folder.mkdir()
    for name in ("a.txt", "b.json", "c.txt"):
        (folder / name).write_text(f"old {name}")
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _refuse_replacing(monkeypatch, name: str) -> None:
    """``os.replace`` onto a file called ``name`` fails as onto an immutable file."""
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst).name == name:
            raise PermissionError(1, "Operation not permitted", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(outputs.os, "replace", replace)


def test_an_output_set_is_all_new_or_all_old(tmp_path, monkeypatch) -> None:
    """The renames wait for the whole set: an error while writing it, or a rename that
    fails half way (a target that cannot be replaced), leaves every old file and no
    temporary behind."""
    folder = tmp_path / "out"
    old = _old_set(folder)
    with pytest.raises(RuntimeError), output_set():  # the third file never comes
        write_text(folder / "a.txt", "new a")
        write_json(folder / "b.json", {"new": True})
        raise RuntimeError("the figure failed")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == old
    with monkeypatch.context() as m:
        _refuse_replacing(m, "c.txt")
        with pytest.raises(PermissionError), output_set():
            write_text(folder / "new.txt", "a file the old set did not have")
            write_text(folder / "a.txt", "new a")
            write_text(folder / "c.txt", "new c")
        # new.txt and a.txt were renamed first: a put back, new.txt removed
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == old
    with output_set():
        write_text(folder / "a.txt", "new a")
        write_json(folder / "b.json", {"new": True})
        write_text(folder / "c.txt", "new c")
    assert sorted(p.name for p in folder.iterdir()) == ["a.txt", "b.json", "c.txt"]
    assert (folder / "c.txt").read_text() == "new c"


def test_simulate_keeps_the_old_run_when_its_figure_fails(run_cli, tmp_path, monkeypatch) -> None:
    """The audit's case: overview.png could not be replaced; trajectory.npz and
    metrics.json were already the new run's. Now all three stay the old run's."""
    scenario = tmp_path / "s.toml"
    scenario.write_text('engine = "linear"\nduration = 0.6\nsettle = 0.2\n')
    out = tmp_path / "o"
    assert run_cli("simulate", str(scenario), "--out", str(out)).returncode == 0
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    scenario.write_text('engine = "linear"\nduration = 0.8\nsettle = 0.2\n')
    _refuse_replacing(monkeypatch, "overview.png")
    result = run_cli("simulate", str(scenario), "--out", str(out))
    assert result.returncode == 1 and "overview.png" in result.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_a_file_that_cannot_be_made_is_named_as_given_not_as_its_temporary() -> None:
    """No file can be made in /proc (ENOENT as root, EACCES otherwise): the error
    named '/proc/.x.json.<pid>.<random>.tmp', a name the user never gave."""
    with pytest.raises(OSError) as info:
        write_text("/proc/x.json", "{}\n")
    assert info.value.filename == "/proc/x.json" and info.value.strerror
    assert info.value.errno is not None and info.value.filename2 is None


def test_an_error_about_another_file_is_left_alone(tmp_path) -> None:
    other = OSError(28, "No space left on device", str(tmp_path / ".y.json.1.a.tmp"))
    with pytest.raises(OSError) as info, outputs.naming_target(tmp_path / "x.json"):
        raise other
    assert info.value is other
