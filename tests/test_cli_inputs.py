"""Hostile and careless input to the command line (issue 9): refused early, in one line.

Every refusal here must come before any work (exit 2, one stderr line, nothing
written); the runs are tiny linear-engine scenarios.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import CliResult
from models.errors import UserError
from sim.scenario import Scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
SHORT = 'engine = "linear"\nduration = 0.6\nsettle = 0.2\n'


def one_line(result: CliResult, code: int = 2) -> str:
    assert result.returncode == code, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


@pytest.fixture()
def scenario(tmp_path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(SHORT)
    return path


# --------------------------------------------------------------------------- item 1


def test_a_fine_timestep_gives_the_same_comfort_figure() -> None:
    """Wk RMS at 0.25 ms and 0.1 ms within 1e-4 of 1 ms (was 598 and 1.2e47 m/s^2).

    The linear engine is exact between samples; what moves with the timestep is
    the hold of the control force over a step and the Wk filter's warping (5e-7
    at 1 kHz): measured 1.8e-5 and 1.9e-5, so 1e-4 leaves a factor of 5 and still
    catches a filter off by a part in ten thousand."""
    wk = {}
    for dt in (1e-3, 2.5e-4, 1e-4):
        s = Scenario.from_mapping(
            {"engine": "linear", "duration": 1.0, "settle": 0.2, "timestep": dt}
        )
        from sim.metrics import trajectory_metrics

        wk[dt] = trajectory_metrics(simulate(s), settle=s.settle)["body_acc_wk_rms"]
    assert wk[2.5e-4] == pytest.approx(wk[1e-3], rel=1e-4)
    assert wk[1e-4] == pytest.approx(wk[1e-3], rel=1e-4)


# --------------------------------------------------------------------------- item 3


def test_metrics_json_is_strict_json(run_cli, tmp_path, scenario) -> None:
    result = run_cli("simulate", str(scenario), "--out", str(tmp_path / "o"))
    assert result.returncode == 0, result.stderr

    def refuse(token):
        raise ValueError(token)

    doc = json.loads((tmp_path / "o" / "metrics.json").read_text(), parse_constant=refuse)
    assert set(doc["software"]) == {"python", "mujoco", "numpy", "scipy"}


# --------------------------------------------------------------------------- item 7


def test_results_out_an_existing_folder_is_refused_before_the_studies(run_cli, tmp_path) -> None:
    start = time.monotonic()
    line = one_line(run_cli("results", "--out", str(tmp_path)))
    assert "is a folder" in line and time.monotonic() - start < 20  # the studies take minutes


def test_sweep_league_md_a_folder_is_refused_before_any_case(run_cli, tmp_path) -> None:
    sweep = tmp_path / "w.toml"
    sweep.write_text(
        '[sweep]\nengine = "linear"\n[grid]\ncontroller = ["passive"]\nroad_class = ["B"]\n'
    )
    out = tmp_path / "out"
    line = one_line(run_cli("sweep", str(sweep), "--out", str(out), "--league-md", str(tmp_path)))
    assert "--league-md" in line and "is a folder" in line
    assert not out.exists()


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_league_md_does_not_replace_another_document(run_cli, tmp_path, command) -> None:
    """--league-md rewrites its file whole: a document that is not a league (the audit
    pointed it at a 248-line paper copy) is refused before anything runs, untouched;
    a league written before is replaced as ever (tests/test_sweep_run.py)."""
    source = {"sweep": "sweeps/smoke.toml", "tune": "tunes/league.toml"}[command]
    paper = tmp_path / "paper_copy.md"
    paper.write_text("# The paper\n\nwhat a user wrote\n")
    out = tmp_path / "out"
    line = one_line(run_cli(command, source, "--out", str(out), "--league-md", str(paper)))
    assert "exists and is not a league table" in line and "paper_copy.md" in line
    assert paper.read_text() == "# The paper\n\nwhat a user wrote\n"
    assert not out.exists()


def test_league_md_may_replace_an_empty_file_or_a_league_with_a_bom(tmp_path) -> None:
    from sim.sweep.league import LEAGUE_HEADING, check_league_target

    (tmp_path / "empty.md").write_text("")
    (tmp_path / "blank.md").write_text("\n  \n")
    (tmp_path / "bom.md").write_bytes(b"\xef\xbb\xbf" + f"{LEAGUE_HEADING}`x`\n".encode())
    for name in ("empty.md", "blank.md", "bom.md", "absent.md"):
        check_league_target(tmp_path / name)  # nothing to lose: no refusal


@pytest.mark.parametrize(
    ("setup", "fragment"),
    [
        (
            lambda d: (d / "o" / "metrics.json").mkdir(parents=True),
            "'metrics.json' in it is a folder",
        ),
        (lambda d: (d / "o").write_text("x"), "exists and is not a folder"),
    ],
)
def test_simulate_out_that_cannot_hold_the_outputs_is_refused_first(
    run_cli, tmp_path, scenario, setup, fragment
) -> None:
    setup(tmp_path)
    line = one_line(run_cli("simulate", str(scenario), "--out", str(tmp_path / "o")))
    assert fragment in line
    assert not (tmp_path / "o" / "trajectory.npz").exists()


def test_an_empty_out_is_refused(run_cli, scenario, tmp_path) -> None:
    line = one_line(run_cli("simulate", str(scenario), "--out", ""))
    assert "empty" in line
    assert not (ROOT / "trajectory.npz").exists()
    line = one_line(run_cli("render", str(scenario), "--out", ""))
    assert line.endswith("the video path is empty (give one, e.g. --out renders/run.mp4)")


# --------------------------------------------------------------------------- item 10


def _npz(path: Path, **override) -> Path:
    s = Scenario.from_mapping({"engine": "linear", "duration": 0.6, "settle": 0.2})
    simulate(s).save(path)
    if override:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        arrays.update(override)
        np.savez(path, **arrays)
    return path


def test_render_of_a_text_file_named_npz_never_suggests_allow_pickle(run_cli, tmp_path) -> None:
    fake = tmp_path / "run.npz"
    fake.write_text("hello, not an archive\n")
    line = one_line(run_cli("render", str(fake), "--out", str(tmp_path / "v.mp4")))
    assert "pickle" not in line and "run.npz" in line


def test_render_of_mismatched_arrays_names_the_file_and_field(run_cli, tmp_path) -> None:
    path = _npz(tmp_path / "run.npz")
    with np.load(path) as data:
        force = data["force"][:-5]
    _npz(path, force=force)
    line = one_line(run_cli("render", str(path), "--out", str(tmp_path / "v.mp4")))
    assert "run.npz" in line and "'force'" in line


def test_render_of_a_meta_json_list_is_one_line(run_cli, tmp_path) -> None:
    path = _npz(tmp_path / "run.npz", meta_json=np.array("[1, 2]"))
    line = one_line(run_cli("render", str(path), "--out", str(tmp_path / "v.mp4")))
    assert "meta_json must be a JSON object" in line


def test_render_height_beyond_the_frame_cap_is_bad_input(run_cli, tmp_path) -> None:
    path = tmp_path / "run.npz"
    path.write_bytes(b"")
    line = one_line(
        run_cli("render", str(path), "--out", str(tmp_path / "v.mp4"), "--height", "100000")
    )
    assert "8192" in line and "EGL" not in line


# --------------------------------------------------------------------------- item 11


def test_a_passive_run_that_diverges_blames_the_road_not_a_force_source(run_cli, tmp_path) -> None:
    bump = tmp_path / "bump.toml"
    bump.write_text(SHORT.replace("0.6", "1.5") + '[road]\ntype = "bump"\nheight = 10.0\n')
    line = one_line(run_cli("simulate", str(bump), "--out", str(tmp_path / "o")), code=1)
    assert "diverged" in line and "road input is too large" in line
    assert "ideal force source" not in line and "gains" not in line


# --------------------------------------------------------------------------- item 12


def test_reproduce_with_a_duration_too_short_names_the_minimum(run_cli, tmp_path) -> None:
    line = one_line(run_cli("reproduce", "--duration", "0.002", "--out", str(tmp_path / "r")))
    assert "at least 1 s" in line
    assert not (tmp_path / "r").exists()


def test_sweep_speed_of_the_wrong_type_names_the_key(run_cli, tmp_path) -> None:
    sweep = tmp_path / "w.toml"
    sweep.write_text('[grid]\ncontroller = ["passive"]\nroad_class = ["B"]\nspeed = ["fast"]\n')
    line = one_line(run_cli("sweep", str(sweep), "--out", str(tmp_path / "o")))
    assert "[grid] speed" in line and "'fast'" in line and "w.toml" in line


# --------------------------------------------------------------------------- item 13


def test_too_many_workers_are_refused_naming_the_limit(run_cli, tmp_path) -> None:
    sweep = tmp_path / "w.toml"
    sweep.write_text('[grid]\ncontroller = ["passive"]\nroad_class = ["B"]\n')
    line = one_line(run_cli("sweep", str(sweep), "--out", str(tmp_path / "o"), "--workers", "5000"))
    assert "at most" in line and "--workers 5000" in line
    assert not (tmp_path / "o").exists()


def test_a_record_that_does_not_fit_in_memory_is_refused_before_running(monkeypatch) -> None:
    import sim.resources
    import sim.runner

    monkeypatch.setattr(sim.resources, "available_memory", lambda: 2**20)  # 1 MiB
    started = []
    monkeypatch.setattr(sim.runner, "check_timestep", lambda *a: started.append(1))
    s = Scenario.from_mapping({"engine": "linear", "duration": 5.0, "settle": 0.2})
    with pytest.raises(UserError, match=r"5,000 steps needs ~.* GiB but 0\.0 GiB"):
        simulate(s)


def test_simulate_draws_progress_on_a_terminal_only(run_cli, tmp_path, scenario) -> None:
    import pty

    leader, follower = pty.openpty()
    try:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "sim.cli",
                "simulate",
                str(scenario),
                "--out",
                str(tmp_path / "tty"),
            ],
            stderr=follower,
            stdout=subprocess.PIPE,
            cwd=ROOT,
            env=ENV,
            timeout=120,
        )
        os.close(follower)
        follower = -1
        drawn = b""
        while True:
            try:
                chunk = os.read(leader, 65536)
            except OSError:
                break
            if not chunk:
                break
            drawn += chunk
    finally:
        if follower >= 0:
            os.close(follower)
        os.close(leader)
    assert proc.returncode == 0
    assert b"simulate [" in drawn and b"600/600" in drawn
    piped = run_cli("simulate", str(scenario), "--out", str(tmp_path / "pipe"))
    assert piped.returncode == 0 and "simulate [" not in piped.stderr  # capsys: not a tty


# ------------------------------------------------- output paths and the commands' own checks


def test_a_file_system_error_is_one_line_naming_the_path(monkeypatch, capsys) -> None:
    """An OSError no check could foresee (a read-only or full disk mid-run) is the
    system's words and the path in one line, exit 1, not a traceback."""
    import errno

    import sim.cli

    def refuse(args):
        raise OSError(errno.EROFS, "Read-only file system", "out/trajectory.npz.tmp")

    args = sim.cli.build_parser().parse_args(["modes"])
    args.func = refuse
    assert sim.cli._run(args) == 1
    err = capsys.readouterr().err
    assert err == "suspension: error: 'out/trajectory.npz.tmp': Read-only file system\n"


def test_an_output_folder_this_process_cannot_write_in_is_refused(
    run_cli, tmp_path, scenario, monkeypatch
) -> None:
    """os.access is what the check asks (root passes every mode bit, so the read-only
    folder is simulated): a folder that exists but refuses writes, as a read-only mount."""
    out = tmp_path / "ro"
    out.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != out and real(p, mode))
    line = one_line(run_cli("simulate", str(scenario), "--out", str(out)))
    assert "'" + str(out) + "': cannot write in it" in line
    line = one_line(run_cli("rig", "--out", str(out / "r.csv")))
    assert "rig CSV file" in line and f"cannot write in '{out}'" in line
    assert list(out.iterdir()) == []


TINY_TUNE = (
    '[tune]\ncontrollers = ["skyhook"]\nengine = "linear"\n[train]\nroad_class = ["B"]\n'
    '[holdout]\nroad_class = ["C"]\n'
)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("rig", "--out", "{d}"), "rig CSV file '{d}' is a folder"),
        (("rig", "--out", "{f}/x.csv"), "is a file, not a folder"),
        (("rig", "--out", "{d}/x.csv", "--rate", "1e9"), "more than 20,000,000"),
        (("rig", "--out", "{d}/x.csv", "--rate", "8"), "cannot record a 5 Hz test"),
        (("fit-damper", "{f}", "--model", "algebraic", "--out", "{f}/d.toml"),
         "device file '{f}/d.toml'"),
        (("tune", "{tune}", "--out", "{f}"), "study folder '{f}' exists and is not a folder"),
        (("tune", "{tune}", "--out", "{d}/t", "--tuning-md", "{d}"), "--tuning-md file"),
        (("tune", "{tune}", "--out", "{d}/t", "--tuning-md", "{m}"), "markers are broken"),
        (("tune", "{tune}", "--out", "{d}/t", "--scheduler", "nohost"), "not a Dask scheduler"),
        (("sweep", "{sweep}", "--out", "{d}/s", "--scheduler", "tcp://h:99999"),
         "[PROTOCOL://]HOST:PORT"),
    ],
    ids=["rig_folder", "rig_under_file", "rig_too_many", "rig_aliased", "fit_under_file",
         "tune_out_file", "tune_md_folder", "tune_md_markers", "tune_scheduler",
         "sweep_scheduler"],
)  # fmt: skip
def test_outputs_and_addresses_are_checked_before_any_work(run_cli, tmp_path, args, fragment):
    d, f = tmp_path / "d", tmp_path / "afile"
    d.mkdir()
    f.write_text("x")
    (tmp_path / "t.toml").write_text(TINY_TUNE)
    (tmp_path / "w.toml").write_text('[grid]\ncontroller = ["passive"]\nroad_class = ["B"]\n')
    from sim.tune.docs import BEGIN

    (tmp_path / "m.md").write_text(f"# Tuning\n\n{BEGIN}\n(its end marker lost)\n")
    names = {"d": d, "f": f, "tune": tmp_path / "t.toml", "sweep": tmp_path / "w.toml",
             "m": tmp_path / "m.md"}  # fmt: skip
    line = one_line(run_cli(*(a.format(**names) for a in args)))
    assert fragment.format(**names) in line
    assert list(d.iterdir()) == [] and f.read_text() == "x"  # nothing written


def test_a_tune_file_whose_device_is_missing_writes_nothing(run_cli, tmp_path) -> None:
    tune = tmp_path / "t.toml"
    tune.write_text(TINY_TUNE.replace("[train]", 'device = "nope.toml"\n[train]'))
    line = one_line(run_cli("tune", str(tune), "--out", str(tmp_path / "study")))
    assert f"tune file '{tune}': [tune] device: device file" in line and "not found" in line
    assert not (tmp_path / "study").exists()


def test_render_with_panels_below_their_minimum_is_bad_input(run_cli, tmp_path) -> None:
    path = _npz(tmp_path / "run.npz")
    line = one_line(run_cli("render", str(path), "--out", str(tmp_path / "v.mp4"),
                            "--width", "160", "--height", "90"))  # fmt: skip
    assert "too small for 1 panel" in line and "--width or --height" in line
    assert not (tmp_path / "v.mp4").exists()


def test_a_trajectory_without_a_required_array_is_bad_input(run_cli, tmp_path) -> None:
    path = _npz(tmp_path / "run.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "x"}
    np.savez(path, **arrays)
    line = one_line(run_cli("render", str(path), "--out", str(tmp_path / "v.mp4")))
    assert "run.npz" in line and "no array x" in line


def _edited(name: str, data) -> np.ndarray:
    """One array of a saved trajectory, edited by hand as the cases below say."""
    t, x = data["t"], data["x"]
    return {
        "x_3_columns": lambda: x[:, :3],
        "x_as_text": lambda: x.astype(str),
        "x_nan": lambda: np.where(np.arange(len(t))[:, None] == 5, np.nan, x),
        "x_1e300": lambda: np.where(np.arange(len(t))[:, None] == 5, 1e300, x),
        "road_inf": lambda: np.where(np.arange(len(t))[:, None] == 5, np.inf, data["road"]),
        "xddot_nan": lambda: np.where(np.arange(len(t))[:, None] == 5, np.nan, data["xddot"]),
        "t_reversed": lambda: t[::-1].copy(),
        "t_repeated": lambda: np.concatenate((t[:10], t[9:-1])),
    }[name]()


@pytest.mark.parametrize(
    ("case", "array", "fragment"),
    [
        ("x_3_columns", "x", "must have shape (600, 7), got (600, 3)"),
        ("x_as_text", "x", "must hold real numbers"),
        ("x_nan", "x", "holds nan at row 5"),
        ("x_1e300", "x", "holds 1e+300 at row 5"),
        ("road_inf", "road", "holds inf at row 5"),
        ("xddot_nan", "xddot", "holds nan at row 5"),
        ("t_reversed", "t", "must increase strictly"),
        ("t_repeated", "t", "must increase strictly, but t[10] = 0.009 s follows t[9] = 0.009 s"),
    ],
)
@pytest.mark.parametrize("command", ["render", "view"])
def test_a_hand_edited_trajectory_is_refused_naming_file_and_array(
    run_cli, monkeypatch, tmp_path, case, array, fragment, command
) -> None:
    """Was a traceback (shape, text) or a video of nonsense with exit 0 (NaN, 1e300, a
    reversed or repeated time); the viewer refuses it before it looks for a display."""
    monkeypatch.setenv("MUJOCO_GL", "egl")  # restored after: 'view' sets glfw for itself
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    path = _npz(tmp_path / "run.npz")
    with np.load(path) as data:
        edited = _edited(case, data)
    _npz(path, **{array: edited})
    out = tmp_path / ("v.mp4" if command == "render" else "s.png")
    args = ("--out", str(out), "--width", "128", "--height", "96")
    if command == "view":
        args = ("--frames", "1", "--screenshot", str(out))
    line = one_line(run_cli(command, str(path), *args))
    assert f"{str(path)!r}: array {array!r} " in line and fragment in line, line
    assert list(tmp_path.iterdir()) == [path]  # nothing written, no temporary left


@pytest.mark.filterwarnings("error")  # pytest keeps warnings off stderr: make them fail
def test_a_sweep_whose_every_case_fails_says_so_in_one_line(run_cli, tmp_path) -> None:
    """No case completed: the league figure says so (its empty heatmaps had printed
    matplotlib's warnings on stderr, 12 lines, before the one error line)."""
    sweep = tmp_path / "w.toml"
    sweep.write_text(
        '[sweep]\nengine = "linear"\nduration = 1.0\nsettle = 0.2\n[grid]\n'
        'controller = ["passive"]\nroad_class = ["H"]\nspeed = [40.0]\n'
    )
    out = tmp_path / "o"
    line = one_line(run_cli("sweep", str(sweep), "--out", str(out), "--workers", "0",
                            "--quiet"), code=1)  # fmt: skip
    assert "1 of 1 cases failed" in line
    assert (out / "league.png").stat().st_size > 1000


def test_a_linear_run_outside_its_validity_is_flagged_beside_its_numbers(
    run_cli, tmp_path, capsys
) -> None:
    rough = tmp_path / "c.toml"
    rough.write_text(SHORT.replace("0.6", "2.0") + '[road]\ntype = "iso8608"\nroad_class = "D"\n')
    from sim.cli import main

    assert main(["simulate", str(rough), "--out", str(tmp_path / "o")]) == 0
    out, err = capsys.readouterr()
    assert "[outside the linear model's validity]; wrote" in out
    assert "warning: outside the linear model's validity" in err


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("render", "x.npz", "--out", "v.mp4", "--fps", "0"), "suspension render: error: argument"),
        (("rig", "--out", "r.csv", "--frequencies", "2,abc"), "'2,abc'"),
        (("reproduce", "--duration", "nan"), "got nan"),
        (("rig", "--model", "bouc-wen", "--device", "d.toml", "--out", "r.csv"), "not allowed"),
        (("bogus",), "invalid choice: 'bogus'"),
        (
            ("simulate", "scenarios/paper.toml", "--out", "o", "--bogus"),
            "suspension simulate: error: unrecognized arguments: --bogus (see suspension simulate",
        ),
        (("tune", "t.toml", "--out", "t", "--trials", "1000000"), "must be at most 100,000"),
    ],
    ids=["fps", "frequencies", "duration", "model_and_device", "command", "unknown", "trials"],
)
def test_a_bad_argument_is_one_line_naming_the_command(args, fragment, capsys) -> None:
    """argparse's own errors too: one line with where to look (no usage block), exit 2."""
    from sim.cli import main

    with pytest.raises(SystemExit) as info:
        main(list(args))
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "--help)" in err, err


def test_a_misspelt_required_key_is_named_as_typed(run_cli, tmp_path) -> None:
    sweep = tmp_path / "w.toml"
    sweep.write_text('[grid]\ncontroler = ["passive"]\nroad_class = ["B"]\n')
    line = one_line(run_cli("sweep", str(sweep), "--out", str(tmp_path / "o")))
    assert "[grid] controler: unknown key (did you mean 'controller'?)" in line


def test_an_overflowing_run_is_its_divergence_line_alone(run_cli, tmp_path) -> None:
    """c_sky = 1e308 overflows numpy in the controller: the divergence check's one line,
    with no RuntimeWarning from numpy printed before it."""
    import warnings

    path = tmp_path / "s.toml"
    path.write_text(SHORT + '[controller]\nname = "skyhook"\nc_sky = 1e308\n')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        line = one_line(run_cli("simulate", str(path), "--out", str(tmp_path / "o")), code=1)
    assert line.startswith("suspension: error: simulation diverged at t = ")
    assert [w for w in caught if issubclass(w.category, RuntimeWarning)] == []


def test_an_empty_mujoco_gl_is_the_default_backend() -> None:
    """MUJOCO_GL set but empty was taken for glfw (mujoco's own default), not egl."""
    from helpers import fresh_python

    code = "from sim.render.gl import select_backend; print(select_backend())"
    assert fresh_python(code, MUJOCO_GL="").strip() == "egl"
    assert fresh_python(code, MUJOCO_GL="  ").strip() == "egl"
