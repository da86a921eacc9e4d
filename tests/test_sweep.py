"""Sweeps: grid expansion, refusal of bad files, the store that loses nothing, Dask recovery.

The Dask tests share one 2-worker local cluster. Cases use the linear engine
and 1.5 s runs (``sweeps/smoke.toml``) so the whole module stays fast.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from models.conventions import CORNERS
from models.errors import UserError
from sim.metrics import trajectory_metrics
from sim.scenario import simulate
from sim.sweep import (
    ResultStore,
    SweepInterrupted,
    case_id,
    dask_client,
    league_frame,
    load_sweep,
    run_case,
    run_sweep,
    sweep_from_mapping,
)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.toml"
CLI = (sys.executable, "-m", "sim.cli")
SMOKE_CASES = 8  # 2 road classes x (passive + skyhook x 2 dampers + lqr)


def _grid(**grid):
    return {"sweep": {"engine": "linear", "duration": 1.5, "settle": 0.5}, "grid": grid}


# --------------------------------------------------------------------------- the grid


def test_grid_is_the_cartesian_product_with_passive_and_lqr_once_per_road_case() -> None:
    sweep = sweep_from_mapping(
        _grid(
            controller=["passive", "fuzzy", "skyhook", "lqr"],
            damper=["ideal", "clipped", "mr"],
            road_class=["A", "C"],
            speed=[10.0, 20.0],
            seed=[0, 1, 2],
        )
    )
    variants = [
        ("passive", "none"),
        *(("fuzzy", d) for d in ("ideal", "clipped", "mr")),
        *(("skyhook", d) for d in ("ideal", "clipped", "mr")),
        ("lqr", "ideal"),
    ]
    expected = set(itertools.product(variants, ("A", "C"), (10.0, 20.0), (0, 1, 2)))
    got = [
        ((i["controller"], i["damper"]), i["road_class"], i["speed"], i["seed"])
        for i in (c.inputs for c in sweep.cases)
    ]
    assert len(got) == len(expected) == 12 * 8 and set(got) == expected
    # the damper mode each case runs: its own, except passive and lqr (ideal)
    for c in sweep.cases:
        recorded = c.inputs["damper"]
        assert c.scenario.damper == ("ideal" if recorded == "none" else recorded)
    case = next(c for c in sweep.cases if c.inputs["controller"] == "fuzzy")
    assert case.scenario.road == {
        "type": "iso8608",
        "road_class": "A",
        "speed": 10.0,
        "seed": 0,
        "correlation": 0.0,
        "dx": 0.05,
    }
    assert (case.scenario.engine, case.scenario.duration, case.scenario.settle) == (
        "linear",
        1.5,
        0.5,
    )
    assert len({c.case_id for c in sweep.cases}) == len(sweep.cases)
    assert [c.index for c in sweep.cases] == list(range(len(sweep.cases)))


def test_vehicle_list_joins_the_grid_and_a_scalar_overrides_every_case() -> None:
    data = _grid(controller=["passive", "skyhook"], road_class=["B"])
    data["vehicle"] = {"m_body": [800.0, 900.0, 1000.0], "k_tyre": 250000.0}
    sweep = sweep_from_mapping(data)
    assert len(sweep.cases) == 3 * 2
    assert sorted({c.scenario.vehicle.m_body for c in sweep.cases}) == [800.0, 900.0, 1000.0]
    assert {c.scenario.vehicle.k_tyre for c in sweep.cases} == {250000.0}
    assert {c.inputs["k_tyre"] for c in sweep.cases} == {250000.0}
    assert sweep.vehicle_keys == ("m_body", "k_tyre")


def test_case_ids_are_stable_and_depend_on_every_input() -> None:
    a = sweep_from_mapping(_grid(controller=["skyhook"], road_class=["B"])).cases[0]
    again = sweep_from_mapping(_grid(controller=["skyhook"], road_class=["B"])).cases[0]
    assert a.case_id == again.case_id == case_id(a.scenario)
    changed = [
        a.scenario.replace(damper="mr"),
        a.scenario.replace(duration=2.0),
        a.scenario.replace(engine="mujoco"),
        a.scenario.replace(road={**a.scenario.road, "seed": 1}),
        a.scenario.replace(vehicle=a.scenario.vehicle.replace(m_body=900.0)),
    ]
    assert len({case_id(s) for s in changed} | {a.case_id}) == len(changed) + 1
    # the label is not an input: renaming changes nothing
    assert case_id(a.scenario.replace(name="other")) == a.case_id


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"sweep": {"duraton": 1.0}, "grid": {}}, "[sweep] duraton: unknown key"),
        (
            _grid(controller=["passive"], road_class=["B"], speeds=[1.0]),
            "[grid] speeds: unknown key",
        ),
        ({**_grid(controller=["passive"], road_class=["B"]), "extra": {}}, "extra: unknown key"),
        ({"sweep": {"engine": "linear"}}, "the [grid] is empty"),
        ({"sweep": {}, "grid": {}}, "the [grid] is empty"),
        (_grid(controller=[], road_class=["B"]), "[grid] controller: must be a non-empty list"),
        (
            _grid(controller="passive", road_class=["B"]),
            "[grid] controller: must be a non-empty list of controller names, got 'passive'",
        ),
        (_grid(controller=["passive", "fuzy"], road_class=["B"]), "unknown 'fuzy'"),
        (_grid(controller=["fuzzy"], damper=["magic"], road_class=["B"]), "unknown 'magic'"),
        (_grid(controller=["fuzzy"], road_class=["Z"]), "[grid] road_class: unknown 'Z'"),
        (_grid(controller=["fuzzy"]), "[grid] road_class: missing (required)"),
        (_grid(controller=["fuzzy"], road_class=["B"], speed=[-5.0]), "speed must be positive"),
        (_grid(controller=["fuzzy"], road_class=["B"], seed=[0, 0]), "repeats case"),
        (
            _grid(controller=["fuzzy"], road_class=["B"], speed=["fast"]),
            "[grid] speed: must be a non-empty list of numbers (m/s), got ['fast']",
        ),
        (_grid(controller=["fuzzy"], road_class=["B"], seed=[0.5]), "[grid] seed: must be"),
        (
            {**_grid(controller=["fuzzy"], road_class=["B"]), "vehicle": {"m_body": "big"}},
            "[vehicle] m_body: must be a number or a non-empty list of numbers, got 'big'",
        ),
        (
            {
                "sweep": {"duration": "long"},
                "grid": _grid(controller=["passive"], road_class=["B"])["grid"],
            },
            "[sweep] duration: input should be a valid number, got 'long'",
        ),
        (
            {**_grid(controller=["fuzzy"], road_class=["B"]), "vehicle": {"mass": 1.0}},
            "[vehicle] mass: unknown key",
        ),
        (
            {**_grid(controller=["fuzzy"], road_class=["B"]), "vehicle": {"m_body": []}},
            "[vehicle] m_body: must be a number or a non-empty list",
        ),
        (
            {
                "sweep": {"duration": 1.0, "settle": 2.0},
                "grid": _grid(controller=["passive"], road_class=["B"])["grid"],
            },
            "[sweep] settle (2 s) must be shorter than duration",
        ),
        (
            {
                "sweep": {"correlation": 2.0},
                "grid": _grid(controller=["passive"], road_class=["B"])["grid"],
            },
            "[sweep] correlation must be between 0",
        ),
    ],
)
def test_bad_sweep_is_refused_with_a_message_naming_the_problem(data, message) -> None:
    with pytest.raises(UserError) as info:
        sweep_from_mapping(data)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_sweep_file_is_refused_before_any_case_runs(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[sweep]\nengine = "linear"\n[grid]\ncontroller = ["skyhook", "nope"]\nroad_class = ["B"]\n'
    )
    out = tmp_path / "out"
    result = subprocess.run(
        [*CLI, "sweep", str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown 'nope'" in lines[0] and "bad.toml" in lines[0]
    assert not out.exists()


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


# --------------------------------------------------------------------------- the league


def _league_row(controller, damper, road_class, seed, wk, travel=0.01, tyre=0.1):
    return {
        "case_id": f"{controller}{damper}{road_class}{seed}",
        "controller": controller,
        "damper": damper,
        "road_class": road_class,
        "speed": 20.0,
        "seed": seed,
        "engine": "linear",
        "duration": 1.0,
        "status": "ok",
        "body_acc_wk_rms": wk,
        **{f"susp_travel_peak_{c}": travel * (1 + (c == "RL")) for c in CORNERS},
        **{f"tyre_load_rel_rms_{c}": tyre * (1 + (c == "FR")) for c in CORNERS},
    }


def test_league_takes_the_median_of_per_road_improvements_over_passive() -> None:
    passive = [1.0, 2.0, 4.0]
    fuzzy = [0.9, 1.0, 4.4]  # +10 %, +50 %, -10 % against passive on the same road
    rows = [_league_row("passive", "none", "C", s, w) for s, w in enumerate(passive)]
    rows += [_league_row("fuzzy", "mr", "C", s, w, travel=0.02) for s, w in enumerate(fuzzy)]
    rows.append({**_league_row("fuzzy", "mr", "D", 0, 9.0), "status": "failed"})
    table = league_frame(rows)
    assert list(table.index) == [("fuzzy (mr)", "C"), ("passive", "C")]  # ranked, failed dropped
    fz = table.loc[("fuzzy (mr)", "C")]
    # median of (10, 50, -10) is 10; the improvement of the medians would be 50
    assert fz["improvement_pct"] == pytest.approx(10.0, abs=1e-9)
    assert fz["wk_rms"] == pytest.approx(1.0)
    assert fz["travel_mm"] == pytest.approx(40.0)  # largest corner (RL: twice), in mm
    assert fz["tyre_pct"] == pytest.approx(20.0)  # largest corner (FR: twice), in %
    assert fz["cases"] == 3
    assert table.loc[("passive", "C"), "improvement_pct"] == 0.0


def test_league_without_passive_has_no_improvement() -> None:
    table = league_frame([_league_row("skyhook", "ideal", "B", 0, 1.0)])
    assert math.isnan(table.loc[("skyhook (ideal)", "B"), "improvement_pct"])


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
    run_sweep(smoke, tmp_path / "here", workers=0, show_progress=False)
    run_sweep(smoke, tmp_path / "dask", client=client, show_progress=False)
    here = pd.read_parquet(tmp_path / "here" / "results.parquet")
    dask = pd.read_parquet(tmp_path / "dask" / "results.parquet")
    assert here["worker"].nunique() == 1 and set(dask["worker"]) != set(here["worker"])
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


def test_a_worker_killed_mid_case_loses_only_that_case_which_dask_retries(
    tmp_path, client, smoke
) -> None:
    victim = smoke.cases[3].case_id
    marker = tmp_path / "killed"
    pids_before = set(client.run(os.getpid).values())
    report = run_sweep(
        smoke,
        tmp_path / "out",
        client=client,
        show_progress=False,
        case_fn=functools.partial(_kill_worker_once, victim=victim, marker=str(marker)),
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
        'road_class = ["A", "B", "C", "D"]\nseed = [0, 1]\n'  # 40 cases, ~15 s on 2 workers
    )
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
    assert 3 <= len(kept) < 40
    assert len(pd.read_parquet(out / "results.parquet")) == len(kept)
