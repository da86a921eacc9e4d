"""``suspension results``: regenerate ``docs/results.md`` from fresh runs.

Every number and every verdict in the document comes from a run made by this
module; nothing is typed by hand. Four studies:

1. the paper's road: passive against the fuzzy controller, ideal and MR;
2. the opposite sign convention (``e`` read as compression);
3. a bump on an otherwise flat road: does the ideal fuzzy controller settle,
   sag or self-excite, and does the MR version?
4. every controller on an ISO 8608 class C road at 20 m/s, with the damper in
   parallel with the passive one (the paper's) and replacing it;
5. where the analytic linear model stops describing the car (:mod:`sim.validity`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Controller, Observation
from controllers.fuzzy import FuzzyController, MamdaniFIS
from controllers.registry import CONTROLLER_NAMES, ignores_damper
from models.damper import MRDamperMode
from models.linear import FullCarLinear, modes_from_state_matrix, state_matrix
from models.mr_damper import MRDamper, MRDamperParams
from models.params import VehicleParams
from sim.findings_report import render_markdown
from sim.metrics import rms, trajectory_metrics
from sim.outputs import write_text
from sim.progress import Progress
from sim.reproduce import paper_scenario
from sim.scenario import Scenario, simulate
from sim.variants import VARIANTS

# Controllers that are an ideal actuator by design (no damper axis): the classes say so.
IDEAL_ONLY = tuple(name for name in CONTROLLER_NAMES if ignores_damper(name))


class SignFlipped:
    """A controller read with the opposite convention: ``e`` = compression.

    Under that reading the inputs are ``-e, -ec``; the rule table is odd, so
    the force is ``-U(e, ec)``.

    Args:
        inner: the controller to flip.
    """

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.name = f"{inner.name}_flipped"

    def reset(self) -> None:
        self.inner.reset()

    def command(self, obs: Observation) -> np.ndarray:
        return -self.inner.command(obs)


def origin_slopes(*, half_width: float = 0.05) -> tuple[float, float]:
    """Slopes ``dU/dE`` and ``dU/dEC`` of the paper's rule surface at the origin.

    Central differences of the exact Mamdani inference over ``+-half_width``
    (normalised units): the surface is piecewise smooth, so this is the
    average slope of the small-signal region.
    """
    fis = MamdaniFIS()
    h = half_width
    u = fis.evaluate(np.array([h, -h, 0.0, 0.0]), np.array([0.0, 0.0, h, -h]))
    return float((u[0] - u[1]) / (2 * h)), float((u[2] - u[3]) / (2 * h))


def small_signal(params: VehicleParams, sign: float) -> dict[str, Any]:
    """The car with the fuzzy controller's small-signal stiffness and damping added.

    Near the origin ``u = ku (S_e e / ke + S_ec ec / kec)``; a force pushing
    the ends apart in proportion to the extension is a stiffness
    ``-ku S_e / ke`` in parallel with the spring, and in proportion to its
    rate a damping ``-ku S_ec / kec``. Added to ``K = T' diag(k) T + ...`` and
    ``C`` of the linear model, they give the small-signal eigenvalues.

    Args:
        params: the vehicle.
        sign: +1 for the project's convention, -1 for the opposite reading.

    Returns:
        ``k_net`` and ``c_net`` per corner (spring + controller, N/m and
        N s/m), ``heave_hz`` (the heave mode's frequency, or None when the
        small-signal car is unstable or has no oscillatory heave mode) and
        ``max_real_root`` (largest real part of any eigenvalue, 1/s; > 0 is
        unstable).
    """
    s_e, s_ec = origin_slopes()
    ctl = FuzzyController.paper()
    k_net = params.k_susp - sign * ctl.ku * s_e / ctl.ke
    c_net = params.c_susp - sign * ctl.ku * s_ec / ctl.kec
    lin = FullCarLinear(params)
    t = lin.T  # the controller force acts like the strut's own: through B = T'
    k = lin.K + t.T @ np.diag(k_net - params.k_susp) @ t
    c = lin.C + t.T @ np.diag(c_net - params.c_susp) @ t
    a = state_matrix(lin.M, c, k)
    eig = np.linalg.eigvals(a)
    heave = [m.freq_hz for m in modes_from_state_matrix(a, lin.mass_diag) if m.label == "heave"]
    oscillatory = bool(heave) and float(eig.real.max()) <= 0.0
    return {
        "k_net": k_net.tolist(),
        "c_net": c_net.tolist(),
        "heave_hz": heave[0] if oscillatory else None,
        "max_real_root": float(eig.real.max()),
    }


@dataclasses.dataclass
class Study:
    """Results of every run the document needs (metrics dictionaries, by name)."""

    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams.paper)
    paper_scenario: dict[str, Any] = dataclasses.field(default_factory=dict)
    iso_scenario: dict[str, Any] = dataclasses.field(default_factory=dict)
    paper: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    paper_clipped: dict[str, Any] = dataclasses.field(default_factory=dict)
    mr_ablation: dict[str, dict[int, dict[str, Any]]] = dataclasses.field(default_factory=dict)
    flipped: dict[str, Any] = dataclasses.field(default_factory=dict)
    bump: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    iso: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    validity: Any = None


def _tail_behaviour(traj: Any, *, after: float) -> dict[str, float]:
    """What is left once the bump has passed (``t >= after``): residual motion, its
    trend, sag and the largest damper force; and the share of the whole run that the
    worst wheel spent off the road (the bump's own lift-off)."""
    t = traj.t
    late = t >= after
    mid = t[late][0] + 0.5 * (t[-1] - t[late][0])
    first = late & (t < mid)
    second = t >= mid
    acc = traj.body_acc
    return {
        "acc_rms_first_half": float(rms(acc[first])),
        "acc_rms_second_half": float(rms(acc[second])),
        "ext_p2p_last": float(np.ptp(traj.ext[second], axis=0).max()),
        "sag_mm": float(1e3 * traj.ext[second].mean(axis=0).min()),
        "heave_mm_last": float(1e3 * traj.x[second, 0].mean()),
        "peak_force": float(np.abs(traj.force[late]).max()),  # what holds the car after
        "off_road_pct": float(100 * (traj.tyre_force <= 0.0).mean(axis=0).max()),  # the run
    }


MR_ABLATION: dict[str, dict[str, float]] = {
    "MR damper as modelled": {},
    "no coil lag": {"tau": 0.0},
    "no off-state force": {"c0_off": 0.0, "fy_off": 0.0},
    "neither": {"tau": 0.0, "c0_off": 0.0, "fy_off": 0.0},
}
"""Skyhook through variants of the MR device on every ISO class C road: which loss is
which."""


ISO_SEEDS = tuple(range(8))
"""The class C roads of section 4: eight draws, so that each gain over passive
carries a 95 % interval over the roads (two roads moved the figures by points)."""


def _iso_scenario(seed: int, duration: float) -> Scenario:
    """ISO 8608 class C at 20 m/s, independent tracks."""
    return Scenario(
        name="iso_c", duration=duration, settle=1.0,
        road={"type": "iso8608", "road_class": "C", "speed": 20.0, "seed": seed,
              "correlation": 0.0, "dx": 0.05},
    )  # fmt: skip


def run_studies(
    *, duration: float = 10.0, iso_seeds: tuple[int, ...] = ISO_SEEDS, validity: bool = True
) -> Study:
    """Every run behind ``docs/results.md`` (about three and a half minutes on two cores).

    Args:
        duration: seconds of the paper-road and ISO runs.
        iso_seeds: the ISO 8608 road seeds.
        validity: also run :func:`sim.validity.validity_study` (about 40 s).
    """
    study = Study()
    n_iso = len(iso_seeds) * (len(IDEAL_ONLY) + 6 * (len(CONTROLLER_NAMES) - len(IDEAL_ONLY)))
    n_ablation = sum(1 for changes in MR_ABLATION.values() if changes) * len(iso_seeds)
    progress = Progress(len(VARIANTS) + 3 + 3 + n_iso + n_ablation, "results")
    base = paper_scenario(duration=duration)
    study.vehicle = base.vehicle
    study.paper_scenario = base.describe()
    study.iso_scenario = _iso_scenario(iso_seeds[0], duration).describe()
    for name, (controller, damper, *_) in VARIANTS.items():
        traj = simulate(base.replace(controller=controller, damper=damper))
        study.paper[name] = trajectory_metrics(traj, settle=base.settle)
        progress.advance(f"paper road: {name}")
    traj = simulate(base.replace(controller="fuzzy", damper="clipped"))
    study.paper_clipped = trajectory_metrics(traj, settle=base.settle)
    progress.advance("paper road: fuzzy_clipped")
    for damper in ("ideal", "mr"):
        scenario = base.replace(controller="fuzzy", damper=damper)
        traj = simulate(scenario, controller=SignFlipped(scenario.make_controller()))
        study.flipped[damper] = trajectory_metrics(traj, settle=base.settle)
        progress.advance(f"opposite sign convention: {damper}")
    lin = FullCarLinear(base.vehicle)
    study.flipped["small_signal"] = {
        "passive_heave_hz": next(m.freq_hz for m in lin.modes() if m.label == "heave"),
        "project": small_signal(base.vehicle, +1),
        "opposite": small_signal(base.vehicle, -1),
        "slopes": origin_slopes(),
    }
    bump = Scenario(
        name="bump", duration=8.0, settle=0.0,
        road={"type": "bump", "height": 0.05, "length": 0.5, "speed": 10.0, "start": 0.5},
    )  # fmt: skip
    for name, (controller, damper, *_) in VARIANTS.items():
        traj = simulate(bump.replace(controller=controller, damper=damper))
        study.bump[name] = _tail_behaviour(traj, after=3.0)
        progress.advance(f"bump: {name}")
    for seed in iso_seeds:
        iso = _iso_scenario(seed, duration)
        for controller in CONTROLLER_NAMES:
            for damper, topology in _iso_actuators(controller):
                run = iso.replace(controller=controller, damper=damper, topology=topology)
                key = iso_key(controller, damper, topology)
                metrics = trajectory_metrics(simulate(run), settle=iso.settle)
                study.iso.setdefault(key, {})[seed] = metrics
                progress.advance(f"ISO C seed {seed}: {key}")
        skyhook_mr = iso.replace(controller="skyhook", damper="mr")
        for label, changes in MR_ABLATION.items():
            if not changes:  # the device as modelled: the table's skyhook/mr run (the same bits)
                study.mr_ablation.setdefault(label, {})[seed] = study.iso["skyhook/mr"][seed]
                continue
            device = MRDamperMode(MRDamper(MRDamperParams(**changes)))
            traj = simulate(skyhook_mr, damper=device)
            study.mr_ablation.setdefault(label, {})[seed] = trajectory_metrics(
                traj, settle=iso.settle
            )
            progress.advance(f"MR ablation seed {seed}: {label}")
    if validity:
        from sim.validity import validity_study

        study.validity = validity_study()
    return study


def _iso_actuators(controller: str) -> list[tuple[str, str]]:
    """(damper mode, topology) of the ISO rows of ``controller``."""
    if controller in IDEAL_ONLY:
        return [("ideal", "parallel")]
    return [(d, t) for t in ("parallel", "replace") for d in ("ideal", "clipped", "mr")]


def iso_key(controller: str, damper: str, topology: str) -> str:
    """Row name of the ISO table: ``passive``, ``skyhook/mr``, ``skyhook/mr/replace``."""
    if controller in IDEAL_ONLY:
        return controller
    return f"{controller}/{damper}" + ("/replace" if topology == "replace" else "")


def write_results(path: str | Path = "docs/results.md", **kwargs: Any) -> Path:
    """Run every study and write the document atomically."""
    league = Path(path).parent / "league_iso_roads.md"
    study = run_studies(**kwargs)
    if study.validity is not None:
        from sim.validity import validity_figure

        validity_figure(study.validity, Path(path).parent / VALIDITY_FIGURE)
    return write_text(
        path, render_markdown(study, league_path=str(league) if league.exists() else None)
    )


VALIDITY_FIGURE = "validity.png"
"""The validity study's figure, written beside the results document."""
