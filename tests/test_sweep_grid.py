"""Sweeps, the file and its grid: expansion, case ids, refusal of bad files."""

from __future__ import annotations

import itertools
import subprocess
import sys

import pytest

from models.errors import UserError
from sim.sweep import (
    case_id,
    sweep_from_mapping,
)

CLI = (sys.executable, "-m", "sim.cli")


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
        (
            {**_grid(controller=["passive"], road_class=["B"]), "extra": {}},
            "[extra]: unknown table",
        ),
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
        (
            _grid(controller=["fuzzy"], road_class=["B"], speed=[-5.0]),
            "[road] speed: input should be greater than 0",
        ),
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
            "[sweep] correlation: input should be less than or equal to 1",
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
