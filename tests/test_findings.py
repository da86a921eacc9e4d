"""The studies behind docs/results.md: sign convention, small-signal analysis, and the
statistics of the ISO road section."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.base import Observation
from controllers.fuzzy import FuzzyController
from sim.findings import SignFlipped, origin_slopes, small_signal
from sim.findings_report import Findings, _change_ci, _replace_lines, paired_difference, paired_gain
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


def _runs(wk_by_seed: dict[int, float]) -> dict[int, dict[str, float]]:
    return {seed: {"body_acc_wk_rms": wk} for seed, wk in wk_by_seed.items()}


_NO_FINDINGS = Findings(
    paper_gain={}, clipped_gain=0.0, passive_acc=0.0, project_acc=0.0, flipped_acc=0.0,
    flipped_mr_acc=0.0, iso_means={}, iso_gain={}, iso_ci={}, ranking=(), mr_worse=(),
    ablation_gain={}, ablation_step={}, replace_mr={},
)  # fmt: skip
"""Findings of nothing: a test replaces the fields its section reads."""


def test_paired_gain_is_the_mean_seed_gain_with_a_student_t_interval() -> None:
    """Against scipy's own t interval of the per-road gains (computed here by hand)."""
    from scipy import stats

    passive = _runs({0: 0.50, 1: 0.62, 2: 0.55, 3: 0.47})
    law = _runs({0: 0.45, 1: 0.60, 2: 0.47, 3: 0.46})
    gains = [100 * (passive[s]["body_acc_wk_rms"] - law[s]["body_acc_wk_rms"])
             / passive[s]["body_acc_wk_rms"] for s in passive]  # fmt: skip
    low, high = stats.t.interval(0.95, len(gains) - 1, loc=np.mean(gains), scale=stats.sem(gains))
    mean, half = paired_gain(law, passive)
    assert mean == pytest.approx(np.mean(gains), rel=1e-12)
    assert (mean - half, mean + half) == pytest.approx((low, high), rel=1e-12)
    # The pairing: a law that scales every road's passive figure by 0.9 gains
    # exactly 10 % with no spread, however different the roads are.
    assert paired_gain(_runs({s: 0.9 * r["body_acc_wk_rms"] for s, r in passive.items()}),
                       passive) == pytest.approx((10.0, 0.0), abs=1e-12)  # fmt: skip
    # One road: no interval.
    single = paired_gain(_runs({0: 0.45}), _runs({0: 0.5}))
    assert single[0] == pytest.approx(10.0) and np.isnan(single[1])


def test_the_ablation_s_device_as_modelled_is_the_scenario_s_mr_damper() -> None:
    """The ablation takes its "as modelled" row from the ISO table's skyhook/mr run
    (sim.findings.run_studies): the MR device of default parameters, as the ablation
    makes its variants, gives that run bit for bit."""
    from models.damper import MRDamperMode
    from models.mr_damper import MRDamper, MRDamperParams
    from sim.findings import MR_ABLATION, _iso_scenario

    assert MR_ABLATION["MR damper as modelled"] == {}
    run = _iso_scenario(3, 1.5).replace(controller="skyhook", damper="mr")
    device = MRDamperMode(MRDamper(MRDamperParams()))
    a, b = simulate(run), simulate(run, damper=device)
    for name in ("x", "force", "current"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_paired_difference_is_the_mean_of_each_road_s_gain_difference() -> None:
    """What one device variant gains over another, road by road, in points over the
    same passive figure (the ablation's steps), against the gains worked here."""
    from scipy import stats

    passive = _runs({0: 0.50, 1: 0.60, 2: 0.40})
    modelled = _runs({0: 0.55, 1: 0.63, 2: 0.44})  # 10, 5, 10 % higher
    faster = _runs({0: 0.52, 1: 0.60, 2: 0.43})  # 4, 0, 7.5 % higher
    steps = [6.0, 5.0, 2.5]  # points gained on each road
    mean, half = paired_difference(faster, modelled, passive)
    assert mean == pytest.approx(np.mean(steps), rel=1e-12)
    low, high = stats.t.interval(0.95, 2, loc=np.mean(steps), scale=stats.sem(steps))
    assert (mean - half, mean + half) == pytest.approx((low, high), rel=1e-12)
    # the same step on every road: no spread; and a variant against itself: nothing
    same = _runs({s: r["body_acc_wk_rms"] - 0.01 * passive[s]["body_acc_wk_rms"]
                  for s, r in modelled.items()})  # fmt: skip
    assert paired_difference(same, modelled, passive) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert paired_difference(modelled, modelled, passive) == (0.0, 0.0)


def test_the_ablation_reads_every_road_paired_with_passive() -> None:
    """The ablation's table and sentence from three roads: each variant's mean Wk RMS
    and its paired gain, each step in points with its interval, worked here."""
    from sim.findings import Study
    from sim.findings_report import _ablation_lines, ablation_findings

    study = Study()
    study.iso = {
        "passive": _runs({0: 0.50, 1: 0.60, 2: 0.40}),
        "skyhook/clipped": _runs({0: 0.45, 1: 0.57, 2: 0.36}),  # 10, 5, 10 % lower
        "skyhook/mr": _runs({0: 0.55, 1: 0.66, 2: 0.44}),  # 10 % higher on each road
    }
    study.mr_ablation = {
        "MR damper as modelled": study.iso["skyhook/mr"],
        "no coil lag": _runs({0: 0.52, 1: 0.63, 2: 0.42}),  # 4, 5, 5 % higher
        "no off-state force": _runs({0: 0.53, 1: 0.63, 2: 0.42}),  # 6, 5, 5 % higher
        "neither": _runs({0: 0.45, 1: 0.57, 2: 0.36}),  # the clipped row's figures
    }
    gain, step = ablation_findings(study)
    found = dataclasses.replace(_NO_FINDINGS, mr_worse=("skyhook",), ablation_gain=gain,
                                ablation_step=step)  # fmt: skip
    text = "\n".join(_ablation_lines(study, found))
    assert "for skyhook on the same 3 roads" in text
    assert f"| MR damper as modelled | 0.550 | {_change_ci(-10.0, 0.0)} |" in text
    assert gain["MR damper as modelled"] == pytest.approx((-10.0, 0.0), abs=1e-12)
    assert step["neither"] == pytest.approx((0.0, 0.0), abs=1e-12)
    lag = step["no coil lag"]
    assert lag[0] == pytest.approx(np.mean([6.0, 5.0, 5.0]), rel=1e-12)
    assert f"coil lag gains {lag[0]:.1f} ± {lag[1]:.1f} points" in text
    assert "(`skyhook/clipped`) by 0.0 ± 0.0 points" in text


def test_a_law_beats_passive_only_where_its_interval_clears_zero() -> None:
    """The replace verdict names as beating passive only the laws whose whole interval
    is lower, and says which ones straddle it."""
    passive = _runs({0: 0.50, 1: 0.60, 2: 0.55})
    study = {
        "passive": passive,
        "clear/mr/replace": _runs({0: 0.45, 1: 0.54, 2: 0.50}),  # ~9-10 % lower on each road
        "noisy/mr/replace": _runs({0: 0.40, 1: 0.66, 2: 0.55}),  # 3.3 % lower, +-38
        "worse/mr/replace": _runs({0: 0.55, 1: 0.66, 2: 0.61}),
    }
    paired = {key: paired_gain(runs, passive) for key, runs in study.items()}
    found = dataclasses.replace(
        _NO_FINDINGS,
        iso_gain={k: g for k, (g, _) in paired.items()},
        iso_ci={k: ci for k, (_, ci) in paired.items()},
        replace_mr={k.split("/")[0]: paired[k][0] for k in study if k.endswith("/replace")},
    )
    assert paired["noisy/mr/replace"][0] > 0  # lower on the mean, and yet:
    text = "\n".join(_replace_lines(found))
    verdict = "clear beats passive through the MR damper beyond the roads' spread; noisy is within"
    assert verdict in text
    assert "worse" not in text.split("Wk RMS")[0]
    assert f"| noisy | - | {_change_ci(*paired['noisy/mr/replace'])} | - |" in text


def test_results_md_names_the_software_in_the_generator_s_words() -> None:
    """The committed docs/results.md carries the line its generator writes, in the same
    words (a line edited by hand, or a generator changed without a rerun, fails here),
    its versions whatever they are."""
    import re
    from pathlib import Path

    from sim.findings_report import _software_line
    from sim.resources import software_label

    pattern = re.escape(_software_line()).replace(r"\ ", " ")
    for version in re.findall(r"\d[\w.+-]*", software_label()):
        pattern = pattern.replace(re.escape(version), r"[\w.+-]+")
    doc = (Path(__file__).resolve().parent.parent / "docs" / "results.md").read_text()
    assert re.search(f"^{pattern}$", doc, flags=re.M), "docs/results.md: rerun suspension results"
