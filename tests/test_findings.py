"""The studies behind docs/results.md: sign convention and small-signal analysis."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import Observation
from controllers.fuzzy import FuzzyController
from sim.findings import SignFlipped, origin_slopes, small_signal
from sim.metrics import trajectory_metrics
from sim.reproduce import paper_scenario
from sim.scenario import simulate


def test_rule_surface_slopes_upward_at_the_origin() -> None:
    """docs/paper.md: under the adopted convention the table is negative stiffness and damping."""
    s_e, s_ec = origin_slopes()
    assert s_e > 0 and s_ec > 0


def test_small_signal_car(params) -> None:
    """Project reading: net corner stiffness below zero, an unstable real root; opposite
    reading: stiffer and more damped than passive, heave mode above the passive 1.38 Hz."""
    project, opposite = small_signal(params, +1.0), small_signal(params, -1.0)
    assert min(project["k_net"]) < 0 and project["max_real_root"] > 0
    assert project["heave_hz"] is None
    np.testing.assert_array_less(params.k_susp, opposite["k_net"])
    np.testing.assert_array_less(params.c_susp, opposite["c_net"])
    assert opposite["max_real_root"] < 0 and opposite["heave_hz"] > 1.5
    # The stiffness and damping added are equal and opposite between the readings.
    np.testing.assert_allclose(
        np.add(project["k_net"], opposite["k_net"]) / 2, params.k_susp, rtol=1e-12
    )


def test_sign_flip_negates_the_force() -> None:
    ctl = FuzzyController.paper()
    z = np.zeros(4)
    e, ec = np.array([0.01, -0.02, 0.03, 0.0]), np.array([0.1, 0.2, -0.3, 0.05])
    obs = Observation(0.0, e, ec, z, z, z, np.zeros(7), np.zeros(7), z)
    np.testing.assert_array_equal(SignFlipped(ctl).command(obs), -ctl.command(obs))


@pytest.mark.parametrize("damper", ["ideal", "mr"])
def test_only_the_adopted_convention_lowers_body_acceleration(damper: str) -> None:
    """docs/paper.md: test both readings on the paper's road; keep the one that improves."""
    base = paper_scenario()
    passive = trajectory_metrics(simulate(base), settle=base.settle)["body_acc_rms"]
    scenario = base.replace(controller="fuzzy", damper=damper)
    ours = trajectory_metrics(simulate(scenario), settle=base.settle)["body_acc_rms"]
    flipped_traj = simulate(scenario, controller=SignFlipped(scenario.make_controller()))
    flipped = trajectory_metrics(flipped_traj, settle=base.settle)["body_acc_rms"]
    assert ours < passive < flipped
