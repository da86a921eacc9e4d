"""Scenario files: validation before anything runs, and the simulate command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from models.errors import UserError
from sim.scenario import Scenario, simulate

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_are_valid(path: Path) -> None:
    scenario = Scenario.from_toml(path)
    assert scenario.make_road().heights(np.array([0.0, 1.0])).shape == (2, 4)


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"durration": 5.0}, "durration: unknown key"),
        ({"duration": "long"}, "duration: input should be a valid number, got 'long'"),
        ({"duration": -1.0}, "duration: input should be greater than 0"),
        ({"timestep": 0.02}, "too coarse for the rear wheel tramp mode"),
        ({"engine": "simulink"}, "engine: input should be 'mujoco', 'linear' or 'lumped'"),
        ({"damper": "magic"}, "[damper] mode: input should be 'ideal', 'clipped' or 'mr'"),
        ({"controller": "pid"}, "controller: must be one of passive"),
        ({"controller": {"name": "skyhook", "c_skyy": 1.0}}, "[controller] c_skyy: unknown key"),
        ({"road": {"type": "sine", "amplitud": 0.02}}, "[road] amplitud: unknown key"),
        (
            {"road": {"type": "iso8608", "road_class": "Q"}},
            "[road] road_class: must be one of A, B",
        ),
        (
            {"road": {"type": "iso8608", "seed": 1.5}},
            "[road] seed: input should be a valid integer",
        ),
        (
            {"road": {"type": "sine", "antisymmetric": 1}},
            "[road] antisymmetric: input should be a valid boolean",
        ),
        ({"road": {"type": "teleport"}}, "[road] type: must be one of sine"),
        (
            {"vehicle": {"m_body": -3.0}},
            "[vehicle] m_body: input should be greater than or equal to 10",
        ),
        ({"vehicle": {"mass": 3.0}}, "[vehicle] mass: unknown key"),
        ({"control_rate": 300.0}, "control_rate 300 Hz must divide the physics rate"),
        ({"settle": 20.0}, "settle (20 s) must be shorter than duration"),
        ({"duration": float("nan")}, "duration: input should be a finite number"),
        ({"road": {"type": ["sine"]}}, "[road] type: must be one of sine"),
        (
            {"controller": {"name": "lqr", "weights": 1.0}},
            "[controller] weights: input should be a valid dictionary",
        ),
        ({"timestep": 0.004, "control_rate": 250.0}, "too coarse for the ISO 2631"),
        ({"road": {"type": "iso8608", "dx": 0.2}}, "[road] dx: input should be less than 0.176"),
        ({"control_rate": 0.05}, "calls the controller less than once"),
        # Sizes that overflowed, ran out of memory, or ran a road that never acted.
        ({"duration": 1e308}, "would take inf steps of 0.001 s; the limit is 10,000,000"),
        ({"timestep": 5e-324}, "would take inf steps"),
        ({"road": {"type": "iso8608", "speed": 1e9}}, "[road] speed: input should be less than"),
        ({"road": {"type": "bump", "speed": 1e308}}, "[road] speed: input should be less than"),
        ({"road": {"type": "iso8608", "dx": 1e-300}}, "[road] dx: input should be greater than"),
        (
            {"duration": 9000.0, "road": {"type": "iso8608", "speed": 100.0, "dx": 0.001}},
            "[road] an ISO 8608 road of 9e+05 m at dx = 0.001 m is 9e+08 samples per track",
        ),
        ({"road": {"type": "sine", "amplitude": 1e308}}, "[road] amplitude: input should be"),
        ({"road": {"type": "pothole", "depth": 1e308}}, "[road] depth: input should be less"),
        ({"road": {"type": "sine", "omega": 1e308}}, "[road] omega 1e+308 rad/s is at or above"),
        (
            {"duration": 1.0, "settle": 0.0, "road": {"type": "bump", "start": 5.0}},
            "[road] start 5 s: the bump reaches the front wheels after the run ends",
        ),
    ],
)
def test_bad_scenarios_name_the_key(data: dict, fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        Scenario.from_mapping(data)
    assert fragment in str(info.value)


def test_defaults_and_overrides() -> None:
    s = Scenario.from_mapping({"vehicle": {"m_body": 950}, "controller": "skyhook"})
    assert s.vehicle.m_body == 950.0 and s.controller == "skyhook"
    assert s.describe()["vehicle_overrides"] == {"m_body": 950.0}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_simulate_command_writes_trajectory_metrics_and_plot(tmp_path: Path) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(
        'name = "short"\nduration = 2.0\nsettle = 0.5\ndamper = "mr"\ncontroller = "fuzzy"\n'
    )
    out = tmp_path / "out"
    result = _cli("simulate", str(scenario), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert {p.name for p in out.iterdir()} == {"trajectory.npz", "metrics.json", "overview.png"}
    doc = json.loads((out / "metrics.json").read_text())
    direct = simulate(Scenario.from_toml(scenario))
    from sim.metrics import trajectory_metrics

    # The command and the Python API give the same numbers, to the bit.
    assert doc["metrics"]["body_acc_rms"] == trajectory_metrics(direct, settle=0.5)["body_acc_rms"]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("durration = 1.0\n", "durration: unknown key"),
        ("duration = 'x'\n", "duration: input should be a valid number"),
        ("timestep = 0.05\n", "too coarse"),
        ("[road]\ntype = 'sine'\nomega = -1.0\n", "[road] omega: input should be greater than 0"),
        ("duration = [\n", "not valid TOML"),
    ],
)
def test_simulate_refuses_bad_files_and_writes_nothing(tmp_path: Path, text: str, fragment) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(text)
    out = tmp_path / "out"
    result = _cli("simulate", str(scenario), "--out", str(out))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("duration = 0.0004\nsettle = 0.0\n", "shorter than two timesteps"),
        ("duration = 1e9\nsettle = 0.0\n", "the limit is 10,000,000"),
    ],
)
def test_impossible_durations_are_refused(tmp_path: Path, text: str, fragment: str) -> None:
    scenario = tmp_path / "odd.toml"
    scenario.write_text(text)
    result = _cli("simulate", str(scenario), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and fragment in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_diverging_run_exits_1_with_one_line(tmp_path: Path) -> None:
    """A skyhook gain far too high for 1 kHz control (c dt / m >> 2) blows up: one line, exit 1.

    MuJoCo's own warning print-out is silenced; the runner reports it once.
    """
    scenario = tmp_path / "unstable.toml"
    scenario.write_text(
        'duration = 5.0\nsettle = 0.5\ndamper = "ideal"\n'
        '[controller]\nname = "skyhook"\nc_sky = 5e6\n'
    )
    result = _cli("simulate", str(scenario), "--out", str(tmp_path / "out"))
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged at t =" in lines[0]
    assert not (tmp_path / "out").exists()


def test_python_constructor_fills_the_road_defaults() -> None:
    """Issue 10: a partial road in Python gets the same defaults as a file (it raised KeyError)."""
    from sim.road import ISO8608RoadSpec

    scenario = Scenario(road={"type": "iso8608", "road_class": "C"}, duration=0.5, settle=0.1)
    assert dict(scenario.road) == ISO8608RoadSpec(road_class="C").model_dump()
    assert (
        scenario.road
        == Scenario.from_mapping(
            {"road": {"type": "iso8608", "road_class": "C"}, "duration": 0.5, "settle": 0.1}
        ).road
    )
    traj = simulate(scenario.replace(engine="linear"))
    assert traj.t.size == 500
    with pytest.raises(UserError, match=r"^scenario: \[road\] speed: input should be greater"):
        Scenario(road={"type": "sine", "speed": -1.0})


def test_scenario_messages_are_one_line_with_file_and_key(tmp_path: Path) -> None:
    """Issue 9 item 12: c_sky = "big" named no key; every problem names file and key path."""
    path = tmp_path / "s.toml"
    cases = {
        '[controller]\nname = "skyhook"\nc_sky = "big"\n': "[controller] c_sky: must be a number",
        '[controller]\nname = "hybrid"\nalpha = 2.0\n': "[controller] alpha: input should be less",
        '[controller]\nname = "lqr"\n[controller.weights]\nacc_ref = -1.0\n': (
            "[controller.weights] acc_ref: input should be greater than 0"
        ),
        '[damper]\nmode = "mr"\n[damper.device]\ntau = -1.0\n': "[damper.device] tau: input",
        '[damper]\nmode = "ideal"\n[damper.device]\ntau = 0.0\n': "needs mode 'mr'",
        "[vehicle]\nm_body = 1e308\n": "[vehicle] m_body: input should be less than or equal",
        "[road]\ntype = 'bump'\ndepth = 0.1\n": "[road] depth: unknown key",
        "[other]\nx = 1\n": "[other]: unknown table",
    }
    for text, fragment in cases.items():
        path.write_text(text)
        with pytest.raises(UserError) as info:
            Scenario.from_toml(path)
        message = str(info.value)
        assert message.startswith(f"scenario file {str(path)!r}: "), message
        assert fragment in message and "\n" not in message, message


def test_damper_table_sets_the_mr_device(tmp_path: Path) -> None:
    """Issue 10: [damper] mode = "mr" with [damper.device]; damper = "mr" stays valid."""
    from models.mr_damper import MRDamperParams

    path = tmp_path / "s.toml"
    path.write_text('[damper]\nmode = "mr"\n[damper.device]\ntau = 0.0\ni_max = 1.5\n')
    scenario = Scenario.from_toml(path)
    assert scenario.damper == "mr"
    assert scenario.damper_device == MRDamperParams(tau=0.0, i_max=1.5)
    assert scenario.make_damper().device.params.i_max == 1.5
    assert scenario.describe()["damper_device"]["tau"] == 0.0
    plain = Scenario.from_mapping({"damper": "mr"})
    assert plain.damper_device is None and plain.make_damper().device.params == MRDamperParams()
    assert "damper_device" not in plain.describe()
