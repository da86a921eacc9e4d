"""Tuning: the tune file, the objectives, the resumable Optuna study on Dask, the outputs.

Studies are tiny (a few trials of 1.5 s runs on the linear engine, one
training road) so the module stays fast; one in-process study is the
reference every other run is compared with bit for bit.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from models.conventions import CORNERS
from models.errors import UserError
from sim.resources import software_label
from sim.scenario import Scenario
from sim.sweep import dask_client, scored_cases
from sim.tune import TuneInterrupted, load_tuned_controller, run_tune, tune_from_mapping
from sim.tune.objective import evaluate_scenarios, road_scenario, score
from sim.tune.report import pareto_front, pick, tuned_toml
from sim.tune.spaces import DEFAULT_SPACES, default_point
from sim.tune.study import journal_storage, recover_journal

ROOT = Path(__file__).resolve().parents[1]
CLI = (sys.executable, "-m", "sim.cli")
TRIALS = 6  # per controller: two batches of 3
# Columns that are the same bits in every run of the same study (not wall time or worker).
SAME = ["controller", "number", "state", "comfort", "road_holding", "constraint", "options"]


def _tiny(**tune):
    return {
        "tune": {
            "controllers": ["skyhook", "fuzzy", "lqr"],
            "damper": "mr",
            "engine": "linear",
            "trials": TRIALS,
            "duration": 1.5,
            "settle": 0.5,
            "batch": 3,
            **tune,
        },
        "train": {"road_class": ["C"], "seed": [0]},
        "holdout": {"road_class": ["B", "D"], "seed": [100]},
    }


def _toml(data) -> str:
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _same(frame: pd.DataFrame, controllers=("skyhook", "fuzzy", "lqr")) -> pd.DataFrame:
    frame = frame[frame["controller"].isin(controllers)]
    params = [c for c in frame.columns if c.startswith("param_") and frame[c].notna().any()]
    return frame[SAME + params].sort_values(["controller", "number"]).reset_index(drop=True)


def _skyhook_only(**tune):
    """The reference's skyhook study alone: studies are per controller and independent."""
    return tune_from_mapping(_tiny(controllers=["skyhook"], **tune))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny study run in this process from scratch: (tune, folder, report)."""
    tune = tune_from_mapping(_tiny())
    out = tmp_path_factory.mktemp("tune_ref")
    report = run_tune(tune, out, workers=0, show_progress=False)
    return tune, out, report


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


# --------------------------------------------------------------------------- the file


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"tune": {"controllers": ["skyhook"], "trails": 3}}, "[tune] trails: unknown key"),
        ({"tune": {"controllers": ["passive"]}}, "[tune.controllers] 0: input should be"),
        ({"tune": {"controllers": []}}, "[tune] controllers: list should have at least 1"),
        ({"tune": {"controllers": ["add", "add"]}}, "lists a value twice"),
        ({"tune": {"controllers": ["add"], "damper": "magic"}}, "[tune] damper: input should be"),
        ({"tune": {"controllers": ["add"], "max_travel": -0.1}}, "[tune] max_travel: input should"),
        ({"tune": {"controllers": ["add"], "max_travel": 80.0}}, "[tune] max_travel: input should"),
        ({"train": {"road_class": ["C"], "speed": [120.0]}}, "[train.speed] 0: input should be"),
        ({"tune": {"controllers": ["add"], "objectives": ["comfort"]}}, "must be both of"),
        ({"tune": {"controllers": ["add"], "settle": 5.0, "duration": 1.0}}, "[tune] settle (5 s)"),
        ({"train": {"road_class": ["Z"]}}, "[train.road_class] 0: input should be 'A'"),
        ({"train": {"road_class": ["C"], "speed": [-1.0]}}, "[train.speed] 0: input should be"),
        ({"holdout": {"road_class": ["C"], "colour": 1}}, "[holdout] colour: unknown key"),
        ({"holdout": None}, "holdout: missing (required)"),
        ({"space": {"add": {"c_sky": {"low": 1.0}}}}, "unknown parameter 'c_sky' of add"),
        ({"space": {"add": {"c_on": {"low": 9.0, "high": 1.0}}}}, "needs finite low < high"),
        ({"space": {"add": {"c_on": {"lo": 9.0}}}}, "[space.add.c_on] lo: unknown key"),
        ({"space": {"lqr": {"force_ref": {"low": 9.0}}}}, "[space.lqr]: lqr is not in [tune]"),
        # Wrong types are refused, never coerced (as in scenario and sweep files).
        ({"tune": {"controllers": ["add"], "duration": True}}, "[tune] duration: input should be"),
        ({"tune": {"controllers": ["add"], "duration": "1.0"}}, "[tune] duration: input should"),
        ({"tune": {"controllers": ["add"], "trials": "2"}}, "[tune] trials: input should be"),
        ({"tune": {"controllers": ["add"], "trials": 2.0}}, "[tune] trials: input should be"),
        ({"train": {"road_class": ["C"], "speed": ["20"]}}, "[train.speed] 0: input should be"),
        ({"train": {"road_class": ["C"], "seed": [True]}}, "[train.seed] 0: input should be"),
        ({"space": {"add": {"c_on": {"low": "1"}}}}, "[space.add.c_on] low: input should be"),
        ({"space": {"add": {"c_on": {"log": "yes"}}}}, "[space.add.c_on] log: input should be"),
    ],
)
def test_a_bad_tune_file_is_one_line_naming_the_key(change, message) -> None:
    data = {
        "tune": {"controllers": ["add"]},
        "train": {"road_class": ["C"]},
        "holdout": {"road_class": ["D"]},
    }
    for key, value in change.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    with pytest.raises(UserError) as info:
        tune_from_mapping(data, source="tune file 'x.toml'")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("tune file 'x.toml': ")
    assert message in text


def test_command_refuses_a_bad_file_in_one_line_exit_2_before_anything_runs(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(_toml(_tiny(trails=3)))
    out = tmp_path / "out"
    proc = subprocess.run(
        [*CLI, "tune", str(bad), "--out", str(out)], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "[tune] trails: unknown key" in proc.stderr
    assert not out.exists()


def test_every_default_space_point_builds_its_controller(params) -> None:
    from controllers.registry import make_controller

    for name, space in DEFAULT_SPACES.items():
        for corner in ("low", "high"):
            point = {p.name: getattr(p, corner) for p in space.params}
            table = space.table(point)
            assert table["name"] == name
            make_controller(name, params, **{k: v for k, v in table.items() if k != "name"})


# --------------------------------------------------------------------------- the objectives


def test_objectives_are_the_league_scores_relative_to_passive() -> None:
    tune = tune_from_mapping(_tiny())
    roads = tune.train
    scenarios = [
        road_scenario(tune.settings, {"name": n}, roads[0]) for n in ("passive", "skyhook")
    ]
    passive, skyhook = evaluate_scenarios(scenarios)
    assert score([passive], [passive], max_travel=0.08).comfort == 1.0
    s = score([skyhook], [passive], max_travel=0.08)
    # independent: the sweep's league computes the same comfort gain from the same rows
    rows = [
        {"status": "ok", "controller": c, "damper": d, "road_class": "C", "speed": 20.0, "seed": 0}
        | m
        for c, d, m in (("passive", "none", passive), ("skyhook", "mr", skyhook))
    ]
    league = scored_cases(rows).set_index("controller")
    assert 100 * (1 - s.comfort) == pytest.approx(
        league.loc["skyhook", "improvement_pct"], rel=1e-12
    )
    assert s.travel == pytest.approx(league.loc["skyhook", "travel_mm"] / 1e3, rel=1e-12)
    assert s.road_holding == pytest.approx(
        league.loc["skyhook", "tyre_pct"] / league.loc["passive", "tyre_pct"], rel=1e-12
    )
    assert s.constraint == pytest.approx(s.travel - 0.08, abs=1e-15)


def test_pick_and_front_follow_their_definitions() -> None:
    rng = np.random.default_rng(3)
    n = 40
    frame = pd.DataFrame(
        {
            "controller": "x",
            "number": np.arange(n),
            "state": np.where(rng.random(n) < 0.1, "failed", "complete"),
            "comfort": rng.uniform(0.6, 1.4, n),
            "road_holding": rng.uniform(0.7, 1.3, n),
            "feasible": rng.random(n) < 0.8,
        }
    )
    ok = frame[(frame["state"] == "complete") & frame["feasible"]]
    brute = [
        i
        for i, r in ok.iterrows()
        if not any(
            (o.comfort <= r.comfort and o.road_holding <= r.road_holding)
            and (o.comfort < r.comfort or o.road_holding < r.road_holding)
            for _, o in ok.iterrows()
        )
    ]
    assert sorted(pareto_front(frame).index) == sorted(brute)
    chosen = pick(frame, "x")
    qualified = ok[ok["road_holding"] <= 1.0]
    assert chosen["comfort"] == qualified["comfort"].min()
    assert chosen.name in brute  # the pick is on the front
    assert pick(frame.assign(road_holding=2.0), "x") is None


# --------------------------------------------------------------------------- the study


def test_a_tiny_study_writes_every_output(reference) -> None:
    tune, out, report = reference
    frame = pd.read_parquet(out / "trials.parquet")
    assert report.complete + report.failed == TRIALS * 3 == len(frame)
    assert set(frame["state"]) <= {"complete", "failed"}
    assert {"param_c_sky", "param_ke_front", "param_force_ref", "comfort", "road_holding"} <= set(
        frame.columns
    )
    assert set(frame["software"]) == {software_label()}  # what each trial ran on
    for name in tune.settings.controllers:
        mine = frame[frame["controller"] == name]
        assert list(mine["number"]) == list(range(TRIALS))
        first = {
            k.removeprefix("param_"): v for k, v in mine.iloc[0].items() if k.startswith("param_")
        }
        default = default_point(name)
        assert {k: first[k] for k in default} == default  # trial 0: the default gains
    assert default_point("fuzzy")["kec_rear"] == 1.0  # the paper's rear domain (erratum 7)
    assert (out / "pareto.png").stat().st_size > 10_000
    text = (out / "tuning.md").read_text()
    assert "| skyhook |" in text and "holdout" in text
    assert f"Made with {software_label()}." in text  # every trial says what it ran on
    # Class C and D roads on the linear engine: its tyres pull (the league shows how often).
    assert "**Outside the linear model's validity.**" in text
    league = (out / "league.md").read_text()
    assert "skyhook tuned (mr)" in league and "| passive |" in league
    assert f"Made with {software_label()}." in league  # the holdout rows say what made them
    for name, number in report.picks.items():
        if number is None:
            assert not (out / "tuned" / f"{name}.toml").exists()
            continue
        row = frame[(frame["controller"] == name) & (frame["number"] == number)].iloc[0]
        assert row["road_holding"] <= 1.0 and row["constraint"] <= 0.0


def test_the_validity_note_names_the_worst_shares_of_a_linear_study() -> None:
    from sim.tune.report import validity_note

    def evaluations(off: float, stop: float, state: str = "complete") -> dict:
        road = {f"tyre_off_road_{c}": 0.0 for c in CORNERS} | {"tyre_off_road_RL": off}
        road |= {f"stop_contact_{c}": 0.0 for c in CORNERS} | {"stop_contact_FR": stop}
        return {("default", "passive", "train"): {"state": state, "metrics": [road]}}

    linear, mujoco = _skyhook_only(), _skyhook_only(engine="mujoco")
    note = validity_note(linear, evaluations(0.165, 0.02))
    assert "16.5 % of the time" in note and "up to 2.0 %" in note
    assert validity_note(linear, evaluations(0.0, 0.0)) == ""
    assert validity_note(linear, evaluations(0.3, 0.3, state="failed")) == ""
    assert validity_note(mujoco, evaluations(0.165, 0.02)) == ""  # lifts off: a real car


def test_tuned_toml_round_trips_into_a_scenario_and_reproduces_its_trial(reference) -> None:
    tune, out, report = reference
    frame = pd.read_parquet(out / "trials.parquet")
    passive = evaluate_scenarios(
        [road_scenario(tune.settings, {"name": "passive"}, r) for r in tune.train]
    )
    checked = 0
    for name, number in report.picks.items():
        if number is None:
            continue
        table = load_tuned_controller(out / "tuned" / f"{name}.toml")
        row = frame[(frame["controller"] == name) & (frame["number"] == number)].iloc[0]
        assert table == json.loads(row["options"])
        scenario = Scenario.from_mapping(
            {"engine": "linear", "duration": 1.5, "settle": 0.5, "controller": table}
        )
        assert scenario.controller == name
        again = evaluate_scenarios([road_scenario(tune.settings, table, r) for r in tune.train])
        s = score(again, passive, max_travel=tune.settings.max_travel)
        assert (s.comfort, s.road_holding) == (row["comfort"], row["road_holding"])  # same bits
        checked += 1
    assert checked >= 2


def test_a_bad_tuned_file_is_one_line(tmp_path) -> None:
    path = tmp_path / "t.toml"
    for text, message in (
        (tuned_toml({"name": "skyhook", "c_sky": -1.0}), "[controller] c_sky: must be finite"),
        (tuned_toml({"name": "skyhoook"}), "[controller] name: must be one of"),
        (tuned_toml({"name": "skyhook", "c_gnd": 1.0}), "[controller] c_gnd: unknown key"),
        ("[controller]\nname = 'add'\n[extra]\n", "[extra]: unknown table"),
    ):
        path.write_text(text)
        with pytest.raises(UserError) as info:
            load_tuned_controller(path)
        assert "\n" not in str(info.value) and message in str(info.value), str(info.value)


def test_on_dask_workers_the_study_is_the_same_bits(reference, client, tmp_path) -> None:
    tune, out, _ = reference
    report = run_tune(tune, tmp_path, client=client, show_progress=False)
    assert report.workers == 2
    expected = _same(pd.read_parquet(out / "trials.parquet"))
    pd.testing.assert_frame_equal(_same(pd.read_parquet(tmp_path / "trials.parquet")), expected)


def test_interrupted_study_keeps_its_trials_and_the_rerun_finishes_the_same_study(
    reference, tmp_path
) -> None:
    _, out, _ = reference
    tune = _skyhook_only()
    with pytest.raises(TuneInterrupted, match="rerun the same command"):
        run_tune(tune, tmp_path, workers=0, show_progress=False, stop_after=4)
    kept = pd.read_parquet(tmp_path / "trials.parquet")
    # trials 0-3 told; 4 and 5 of the second batch were asked and are left in flight
    assert list(kept["state"]) == ["complete"] * 4 + ["running"] * 2
    report = run_tune(tune, tmp_path, workers=0, show_progress=False)
    assert report.ran == TRIALS - 4
    expected = _same(pd.read_parquet(out / "trials.parquet"), ["skyhook"])
    pd.testing.assert_frame_equal(_same(pd.read_parquet(tmp_path / "trials.parquet")), expected)
    # nothing left to do: a rerun runs no trial and keeps the picks
    again = run_tune(tune, tmp_path, workers=0, show_progress=False)
    assert again.ran == 0 and again.picks == report.picks


def test_a_larger_trials_adds_to_the_same_study(reference, tmp_path) -> None:
    _, out, _ = reference
    tune = _skyhook_only()
    run_tune(tune, tmp_path, trials=3, workers=0, show_progress=False)  # one batch
    assert len(pd.read_parquet(tmp_path / "trials.parquet")) == 3
    report = run_tune(tune, tmp_path, trials=TRIALS, workers=0, show_progress=False)
    assert report.ran == 3
    expected = _same(pd.read_parquet(out / "trials.parquet"), ["skyhook"])
    pd.testing.assert_frame_equal(_same(pd.read_parquet(tmp_path / "trials.parquet")), expected)


def test_a_folder_of_another_study_is_refused(reference, tmp_path) -> None:
    run_tune(_skyhook_only(), tmp_path, trials=1, workers=0, show_progress=False)
    other = _skyhook_only(max_travel=0.05)
    with pytest.raises(UserError, match="another tune file"):
        run_tune(other, tmp_path, workers=0, show_progress=False)
    report = run_tune(other, tmp_path, trials=1, workers=0, show_progress=False, force=True)
    assert report.ran == 1


def test_a_diverging_trial_is_a_failed_row_with_its_reason(tmp_path) -> None:
    data = _tiny(controllers=["skyhook"], damper="ideal", trials=3)
    # an ideal force source at 2-5 MN s/m self-excites at a 1 kHz control rate
    data["space"] = {"skyhook": {"c_sky": {"low": 2e6, "high": 5e6}}}
    tune = tune_from_mapping(data)
    report = run_tune(tune, tmp_path, workers=0, show_progress=False)
    frame = pd.read_parquet(tmp_path / "trials.parquet")
    assert list(frame["state"]) == ["failed"] * 3
    assert frame["error"].str.startswith("SimulationDiverged: simulation diverged at t =").all()
    assert frame["comfort"].isna().all()
    assert report.failed == 3 and report.picks == {"skyhook": None}
    assert "no pick" in (tmp_path / "tuning.md").read_text()


def test_a_journal_left_by_a_killed_run_is_recovered(reference, tmp_path) -> None:
    import optuna

    from sim.tune.study import recover_journal

    _, out, _ = reference
    journal = tmp_path / "study.journal"
    journal.write_bytes((out / "study.journal").read_bytes() + b'{"op_code": 6, "trial_id"')
    (tmp_path / "study.journal.lock").symlink_to(tmp_path / "gone")  # its holder was killed
    recover_journal(tmp_path)
    assert not (tmp_path / "study.journal.lock").is_symlink()
    assert journal.read_bytes() == (out / "study.journal").read_bytes()
    mine = optuna.load_study(study_name="lqr", storage=journal_storage(tmp_path))
    theirs = optuna.load_study(study_name="lqr", storage=journal_storage(out))
    assert [t.values for t in mine.trials] == [t.values for t in theirs.trials]


def test_a_trial_killed_before_its_parameters_were_stored_is_completed(tmp_path) -> None:
    from sim.tune.study import open_study

    tune = _skyhook_only(trials=2)
    study = open_study(journal_storage(tmp_path), tune, "skyhook")
    study.ask()  # created, RUNNING, no parameter yet: as a kill right after the ask leaves it
    report = run_tune(tune, tmp_path, workers=0, show_progress=False)
    frame = pd.read_parquet(tmp_path / "trials.parquet")
    assert report.ran == 2 and list(frame["state"]) == ["complete"] * 2
    space = DEFAULT_SPACES["skyhook"].params[0]
    assert space.low <= frame["param_c_sky"].min() and frame["param_c_sky"].max() <= space.high


def _finished(out: Path) -> int:
    """Trials told so far, read from the journal's lines without taking its lock."""
    from optuna.storages.journal._storage import JournalOperation
    from optuna.trial import TrialState

    try:
        lines = (out / "study.journal").read_text().splitlines()
    except OSError:
        return 0
    done = 0
    for line in lines:
        try:
            log = json.loads(line)
        except ValueError:  # a line being written
            continue
        if log.get("op_code") == JournalOperation.SET_TRIAL_STATE_VALUES and log.get("state") in (
            TrialState.COMPLETE,
            TrialState.FAIL,
        ):
            done += 1
    return done


@pytest.mark.parametrize("how", ["ctrl_c", "kill"])
def test_a_stopped_command_keeps_its_trials_and_the_rerun_reaches_the_count(tmp_path, how) -> None:
    """Ctrl-C: exit 130 in one line; SIGKILL: nothing written at the end. Either way the
    finished trials are in the journal and the same command finishes the study."""
    n = 18
    path = tmp_path / "t.toml"
    path.write_text(_toml(_tiny(controllers=["skyhook"], trials=n, duration=3.0)))
    out = tmp_path / "out"
    cmd = [*CLI, "tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while _finished(out) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT if how == "ctrl_c" else signal.SIGKILL)
    _, stderr = proc.communicate(timeout=60)
    kept = _finished(out)
    assert 3 <= kept < n, "the study finished before it could be stopped"
    if how == "ctrl_c":
        assert proc.returncode == 130, stderr
        assert stderr.strip().count("\n") == 0 and "rerun the same command" in stderr
        frame = pd.read_parquet(out / "trials.parquet")
        assert (frame["state"] != "running").sum() == kept
    else:
        assert proc.returncode == -signal.SIGKILL
    import optuna

    recover_journal(out)  # as the rerun will: the kill may have left the journal locked
    before = optuna.load_study(study_name="skyhook", storage=journal_storage(out))
    earlier = {t.number: t.values for t in before.get_trials() if t.values is not None}
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    frame = pd.read_parquet(out / "trials.parquet")
    assert list(frame["number"]) == list(range(n)) and (frame["state"] == "complete").all()
    by_number = frame.set_index("number")
    for number, values in earlier.items():  # kept, not recomputed differently
        assert [by_number.loc[number, "comfort"], by_number.loc[number, "road_holding"]] == values
    assert math.isfinite(by_number["comfort"].min())


def test_docs_splice_replaces_only_the_generated_section() -> None:
    from sim.tune.docs import BEGIN, END, splice

    document = f"# Method\n\ntext\n\n{BEGIN}\n\nold\n\n{END}\n\nafter\n"
    out = splice(document, "# Tuned controllers\n\nnew table\n")
    assert (
        out
        == f"# Method\n\ntext\n\n{BEGIN}\n\n## Tuned controllers\n\nnew table\n\n{END}\n\nafter\n"
    )
    assert splice(out, "# T\n\nnewer\n").count(BEGIN) == 1
    assert splice("# Doc\n", "x").endswith(f"{BEGIN}\n\nx\n\n{END}\n")
    with pytest.raises(ValueError, match="markers are broken"):
        splice(f"{END}\n{BEGIN}\n", "x")


def test_a_tune_file_is_named_in_titles_and_messages(tmp_path) -> None:
    from sim.tune import load_tune

    path = tmp_path / "mine.toml"
    path.write_text(_toml(_tiny()))
    assert load_tune(path).source == str(path)
    path.write_text(_toml(_tiny(trails=1)))
    with pytest.raises(UserError, match=r"^tune file '.*mine.toml': \[tune\] trails"):
        load_tune(path)


def test_a_scenario_names_a_tuned_file_relative_to_itself(tmp_path) -> None:
    """``[controller] file = "tuned/skyhook.toml"`` is the tuned table itself (the same
    Scenario as writing the table out), and the file must be the table's only key."""
    (tmp_path / "tuned").mkdir()
    (tmp_path / "tuned" / "skyhook.toml").write_text(
        tuned_toml({"name": "skyhook", "c_sky": 1234.5})
    )
    path = tmp_path / "s.toml"
    path.write_text(
        'engine = "linear"\nduration = 3.0\n[controller]\nfile = "tuned/skyhook.toml"\n'
    )
    scenario = Scenario.from_toml(path)
    assert scenario.controller == "skyhook" and dict(scenario.controller_options) == {
        "c_sky": 1234.5
    }
    path.write_text('[controller]\nfile = "tuned/skyhook.toml"\nc_sky = 1.0\n')
    with pytest.raises(UserError, match="file: must be the table's only key"):
        Scenario.from_toml(path)
