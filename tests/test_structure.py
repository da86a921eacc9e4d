"""Issue 10's structure: named layouts, names defined once, no import-time global state."""

from __future__ import annotations

import json

import numpy as np

from controllers.base import (
    OBSERVATION_LAYOUT,
    OBSERVATION_PACKED_SIZE,
    Observation,
    observation_from_packed,
)
from helpers import fresh_python
from models.conventions import CORNERS, N_COORDS, N_CORNERS


def test_observation_layout_covers_every_array_field_once() -> None:
    """The packed layout tiles 0..34 exactly, in the Observation's field order."""
    arrays = [f for f in Observation._fields if f not in ("t", "road")]
    assert list(OBSERVATION_LAYOUT) == arrays
    covered = np.concatenate([np.arange(34)[s] for s in OBSERVATION_LAYOUT.values()])
    np.testing.assert_array_equal(covered, np.arange(OBSERVATION_PACKED_SIZE))
    assert OBSERVATION_PACKED_SIZE == 5 * N_CORNERS + 2 * N_COORDS
    packed = np.arange(OBSERVATION_PACKED_SIZE, dtype=float)
    obs = observation_from_packed(1.5, packed, np.zeros(4))
    np.testing.assert_array_equal(obs.ext_rate, [4, 5, 6, 7])
    np.testing.assert_array_equal(obs.xdot, np.arange(27, 34))


def test_metric_rows_are_the_metric_names(tmp_path) -> None:
    """flat() gives one column per scalar metric and one per corner, named from the fields."""
    from sim.metrics import TrajectoryMetrics, trajectory_metrics
    from sim.scenario import Scenario, simulate

    traj = simulate(Scenario(engine="linear", duration=1.0, settle=0.2))
    m = trajectory_metrics(traj, settle=0.2)
    expected = []
    for name in TrajectoryMetrics.names():
        value = getattr(m, name)
        expected += [f"{name}_{c}" for c in CORNERS] if isinstance(value, dict) else [name]
    assert list(m.flat()) == expected
    assert m.flat()["susp_defl_rms_RL"] == m["susp_defl_rms"]["RL"] == m.susp_defl_rms["RL"]
    assert json.loads(json.dumps(m.as_dict())) == m.as_dict()
    assert dict(m) == m.as_dict()


def test_variant_names_are_defined_once() -> None:
    from sim import plots
    from sim.render import video
    from sim.reproduce import VARIANTS as REPRODUCED
    from sim.variants import VARIANTS

    assert REPRODUCED is VARIANTS
    assert list(video.VARIANT_LABELS) == list(VARIANTS)
    assert [plots._style(n)["label"] for n in VARIANTS] == [v.label for v in VARIANTS.values()]


def test_importing_changes_no_global_state() -> None:
    """sim.plots leaves matplotlib's backend alone; the engine sets no MuJoCo hook on import."""
    code = (
        "import matplotlib\n"
        "import sim.plots, sim.mujoco_engine as eng, sim.cli\n"
        "assert matplotlib.get_backend().lower() == 'svg', matplotlib.get_backend()\n"
        "assert not eng._WARNING_HOOK_SET\n"
        "from models.params import VehicleParams\n"
        "eng.MujocoCar(VehicleParams.paper())\n"
        "assert eng._WARNING_HOOK_SET\n"
    )
    fresh_python(code, MPLBACKEND="svg")


def test_the_command_line_and_the_packages_start_without_scipy() -> None:
    """SciPy (0.25 s of import) loads only where it is used: a command that never
    designs an LQR, integrates the device model or filters a record never pays it."""
    code = (
        "import sys, sim, sim.cli, sim.runner, sim.scenario, controllers, models\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')\n"
        "assert not loaded, loaded[:5]\n"
    )
    fresh_python(code)


def test_runs_and_their_metrics_need_no_scipy_signal() -> None:
    """SciPy's signal package (0.6 s of import: it loads scipy.stats) stays out of a
    single run and its ISO 2631 metrics (sim.metrics writes out the Wk filter) and
    out of a batch's (the compiled fold filters): no sweep worker pays it."""
    code = (
        "import sys\n"
        "from sim.scenario import Scenario, simulate\n"
        "from sim.metrics import trajectory_metrics\n"
        "from sim.batch import batch_metrics\n"
        "scenario = Scenario(duration=1.0, settle=0.2)\n"
        "trajectory_metrics(simulate(scenario))\n"
        "batch_metrics([scenario, scenario.replace(engine='linear')])\n"
        "loaded = sorted(m for m in sys.modules if m.startswith('scipy.signal'))\n"
        "assert not loaded, loaded[:5]\n"
    )
    fresh_python(code)


def test_road_speed_is_a_typed_field_with_no_fallback(tmp_path) -> None:
    """The video and the viewer read Trajectory.road_speed (saved and loaded), never a
    silent 20 m/s (the viewer did until this was one function)."""
    import dataclasses

    import pytest

    from models.errors import UserError
    from sim.render.scene import road_speed
    from sim.runner import Trajectory
    from sim.scenario import Scenario, simulate

    scenario = Scenario(engine="linear", duration=1.0, settle=0.1, road={"type": "bump"})
    traj = simulate(scenario)
    assert traj.road_speed == 10.0  # the bump's default speed, not the sine's 20 m/s
    assert Trajectory.load(traj.save(tmp_path / "run.npz")).road_speed == 10.0
    with pytest.raises(UserError, match="no road speed"):
        road_speed(dataclasses.replace(traj, road_speed=None))
