"""A device file in use: named by a scenario or a sweep, recorded by the run (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from models.device import device_toml, load_device
from models.errors import UserError
from models.mr_damper import MRDamperParams, SpencerParams
from sim.scenario import Scenario, simulate
from sim.sweep import sweep_from_mapping

FAST = {"duration": 0.6, "settle": 0.1, "engine": "linear", "controller": "skyhook"}


@pytest.fixture()
def device_file(tmp_path):
    path = tmp_path / "devices" / "stiff.toml"
    path.parent.mkdir()
    # Different from the built-in device, so the file demonstrably takes effect.
    params = MRDamperParams(c0_off=300.0, fy_per_amp=700.0, tau=0.005)
    path.write_text(device_toml(params, input_name="current"))
    return path


def _scenario_file(tmp_path, device: str, *, mode: str = "mr") -> str:
    text = "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in FAST.items())
    path = tmp_path / "s.toml"
    path.write_text(f'{text}\n[damper]\nmode = "{mode}"\ndevice = "{device}"\n')
    return str(path)


def test_a_scenario_file_names_a_device_relative_to_itself(tmp_path, device_file) -> None:
    """The run equals one with the device's damper mode given by hand (same arithmetic:
    bit-identical), differs from the built-in device, and records the file's hash."""
    scenario = Scenario.from_toml(_scenario_file(tmp_path, "devices/stiff.toml"))
    traj = simulate(scenario)
    by_hand = simulate(
        scenario.replace(damper_device=None), damper=load_device(device_file).damper()
    )
    builtin = simulate(scenario.replace(damper_device=None))
    np.testing.assert_array_equal(traj.force, by_hand.force)
    assert not np.array_equal(traj.force, builtin.force)
    record = traj.meta["damper_device"]
    assert record["device_sha256"] == load_device(device_file).sha256
    assert record["device_model"] == "algebraic" and record["device_params"]["c0_off"] == 300.0


def test_a_bouc_wen_device_file_runs_in_the_loop(tmp_path) -> None:
    path = tmp_path / "bw.toml"
    path.write_text(device_toml(SpencerParams(), input_name="voltage", u_max=2.25))
    traj = simulate(Scenario.from_toml(_scenario_file(tmp_path, str(path))))
    assert traj.meta["damper_device"]["device_model"] == "bouc-wen"
    assert np.nanmax(traj.current) <= 2.25 + 1e-12  # the filtered voltage stays in range


def test_a_device_needs_mode_mr_and_a_file_that_loads(tmp_path, device_file) -> None:
    with pytest.raises(UserError, match="needs mode 'mr'"):
        Scenario.from_toml(_scenario_file(tmp_path, str(device_file), mode="ideal"))
    with pytest.raises(UserError, match="not found") as info:
        Scenario.from_toml(_scenario_file(tmp_path, "devices/missing.toml"))
    assert "\n" not in str(info.value)
    # A device file's own message, as it stands: no ", got <the path>" after it (it was
    # there twice), and a missing model is "missing", not "got None".
    (tmp_path / "devices").mkdir(exist_ok=True)
    (tmp_path / "devices" / "empty.toml").write_text("")
    with pytest.raises(UserError) as info:
        Scenario.from_toml(_scenario_file(tmp_path, "devices/empty.toml"))
    assert str(info.value).endswith(
        "empty.toml': model: missing (required: one of 'algebraic', 'bouc-wen')"
    ), info.value
    with pytest.raises(UserError, match=r"\[damper\] device: the device file path is empty"):
        Scenario.from_toml(_scenario_file(tmp_path, ""))  # was "'<folder>' is a directory"


def test_a_sweep_gives_its_device_to_every_mr_case(tmp_path, device_file) -> None:
    data = {
        "sweep": {"engine": "linear", "duration": 1.0, "settle": 0.2, "device": str(device_file)},
        "grid": {"controller": ["skyhook"], "damper": ["ideal", "mr"], "road_class": ["B"]},
    }
    cases = sweep_from_mapping(data).cases
    devices = {c.inputs["damper"]: c.scenario.damper_device for c in cases}
    assert devices == {"ideal": None, "mr": str(device_file)}
    data["sweep"]["device"] = str(tmp_path / "nope.toml")
    with pytest.raises(UserError, match=r"\[sweep\] device"):
        sweep_from_mapping(data)
