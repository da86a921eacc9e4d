"""The validity study and the validity metrics: linear against MuJoCo by road amplitude."""

from __future__ import annotations

import numpy as np
import pytest

from sim.metrics import trajectory_metrics, validity_warning
from sim.scenario import Scenario, simulate
from sim.validity import validity_figure, validity_markdown, validity_study


@pytest.fixture(scope="module")
def study():
    return validity_study(heights=(0.0025, 0.10), classes=("A", "D"), speeds=(30.0,),
                          duration=2.0, settle=0.5)  # fmt: skip


def test_small_roads_agree_and_large_ones_leave_the_linear_model(study) -> None:
    """ISO A and a 2.5 mm bump stay linear: NRMSE below 0.1 % (the small-signal agreement
    is 1e-4), nothing lifts; ISO D at 30 m/s and a 10 cm bump lift wheels and touch
    stops, and the linear model is off by more than 10 % there (measured ~100 %)."""
    small_bump, big_bump = study.bumps
    iso_a, iso_d = study.iso[30.0]
    for case in (small_bump, iso_a):
        assert case.nrmse_worst < 1e-3
        assert case.tyre_off_road == case.stop_contact == case.linear_tyre_pull == 0.0
    for case in (big_bump, iso_d):
        assert case.nrmse_worst > 0.1
        assert case.tyre_off_road > 0.0 and case.stop_contact > 0.0
        assert case.linear_tyre_pull > 0.0
    assert study.first_bump_lift() == study.first_bump_stop() == 0.10
    assert study.first_iso(30.0, "tyre_off_road") == "D"


def test_study_writes_a_figure_and_a_section(study, tmp_path) -> None:
    path = validity_figure(study, tmp_path / "validity.png")
    assert path.stat().st_size > 10_000
    text = validity_markdown(study)
    assert text.startswith("## Where the linear model stops being a car")
    assert "| 30 | D |" in text and "a wheel first leaves the road at 10 cm" in text


def test_metrics_carry_the_validity_shares_on_every_engine() -> None:
    """The same definitions everywhere: a pothole that lifts a wheel on MuJoCo (and on the
    lumped engine, for as long to 0.005 of the window) makes the linear tyre pull, and
    the linear run says it is outside its validity."""
    sc = Scenario.from_mapping(
        {"road": {"type": "pothole", "depth": 0.1, "speed": 10.0}, "duration": 2.0, "settle": 0.2}
    )
    by_engine = {e: simulate(sc, e) for e in ("linear", "mujoco", "lumped")}
    metrics = {e: trajectory_metrics(t, settle=0.2) for e, t in by_engine.items()}
    for m in metrics.values():
        assert m["outside_linear_validity"] is True
        assert set(m["tyre_off_road"]) == set(m["stop_contact"]) == {"FL", "RL", "FR", "RR"}
    off = {e: np.array(list(m["tyre_off_road"].values())) for e, m in metrics.items()}
    assert off["mujoco"].max() > 0.0
    assert off["linear"].max() > 0.0
    np.testing.assert_allclose(off["lumped"], off["mujoco"], atol=5e-3)
    assert "outside the linear model's validity" in validity_warning(by_engine["linear"],
                                                                     metrics["linear"])  # fmt: skip
    assert validity_warning(by_engine["mujoco"], metrics["mujoco"]) == ""
    calm = simulate(sc.replace(road={"type": "sine"}), "linear")
    calm_metrics = trajectory_metrics(calm, settle=0.2)
    assert calm_metrics["outside_linear_validity"] is False
    assert validity_warning(calm, calm_metrics) == ""
