"""``suspension results``: regenerate ``docs/results.md`` from fresh runs.

Every number and every verdict in the document comes from a run made by this
module; nothing is typed by hand. Four studies:

1. the paper's road: passive against the fuzzy controller, ideal and MR;
2. the opposite sign convention (``e`` read as compression);
3. a bump on an otherwise flat road: does the ideal fuzzy controller settle,
   sag or self-excite, and does the MR version?
4. every controller on an ISO 8608 class C road at 20 m/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Controller, Observation
from controllers.fuzzy import FuzzyController, MamdaniFIS
from controllers.registry import CONTROLLER_NAMES, ignores_damper
from models.conventions import CORNERS
from models.damper import MRDamperMode
from models.linear import FullCarLinear, modes_from_state_matrix, state_matrix
from models.mr_damper import MRDamper, MRDamperParams
from models.params import VehicleParams
from sim.metrics import improvement, rms, trajectory_metrics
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
    mr_ablation: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    flipped: dict[str, Any] = dataclasses.field(default_factory=dict)
    bump: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    iso: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)


def _tail_behaviour(traj: Any, *, after: float) -> dict[str, float]:
    """What is left once the bump has passed: residual motion, its trend, and sag."""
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
        "peak_force": float(np.abs(traj.force).max()),
    }


MR_ABLATION: dict[str, dict[str, float]] = {
    "MR damper as modelled": {},
    "no coil lag": {"tau": 0.0},
    "no off-state force": {"c0_off": 0.0, "fy_off": 0.0},
    "neither": {"tau": 0.0, "c0_off": 0.0, "fy_off": 0.0},
}
"""Skyhook through variants of the MR device on ISO class C: which loss is which."""


def _iso_scenario(seed: int, duration: float) -> Scenario:
    """ISO 8608 class C at 20 m/s, independent tracks."""
    return Scenario(
        name="iso_c", duration=duration, settle=1.0,
        road={"type": "iso8608", "road_class": "C", "speed": 20.0, "seed": seed,
              "correlation": 0.0, "dx": 0.05},
    )  # fmt: skip


def run_studies(*, duration: float = 10.0, iso_seeds: tuple[int, ...] = (0, 1)) -> Study:
    """Every run behind ``docs/results.md`` (about a minute on two cores)."""
    study = Study()
    n_iso = len(iso_seeds) * (len(IDEAL_ONLY) + 3 * (len(CONTROLLER_NAMES) - len(IDEAL_ONLY)))
    progress = Progress(len(VARIANTS) + 3 + 3 + n_iso + len(MR_ABLATION), "results")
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
            dampers = ("ideal",) if controller in IDEAL_ONLY else ("ideal", "clipped", "mr")
            for damper in dampers:
                traj = simulate(iso.replace(controller=controller, damper=damper))
                key = f"{controller}/{damper}" if controller not in IDEAL_ONLY else controller
                study.iso.setdefault(key, {})[seed] = trajectory_metrics(traj, settle=iso.settle)
                progress.advance(f"ISO C seed {seed}: {key}")
    iso0 = _iso_scenario(iso_seeds[0], duration).replace(controller="skyhook", damper="mr")
    for label, changes in MR_ABLATION.items():
        device = MRDamper(MRDamperParams(**changes))
        traj = simulate(iso0, damper=MRDamperMode(device))
        study.mr_ablation[label] = trajectory_metrics(traj, settle=iso0.settle)
        progress.advance(f"MR ablation: {label}")
    return study


def _fmt(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}g}"


def _change(improvement_pct: float) -> str:
    """``+25`` (an improvement) -> ``"25.0 % lower"``; ``-40`` -> ``"40.0 % higher"``."""
    return f"{abs(improvement_pct):.1f} % {'lower' if improvement_pct >= 0 else 'higher'}"


def _verdict(improvement_pct: float) -> str:
    return "holds" if improvement_pct > 0 else "**does not hold**"


def _max_corner(m: Mapping[str, float]) -> float:
    return max(m[c] for c in CORNERS)


def render_markdown(study: Study, *, league_path: str | None = None) -> str:
    """The results document, every number and verdict from ``study``."""
    p = study.paper
    imp = {name: improvement(p[name], p["passive"]) for name in p if name != "passive"}
    lines = [
        "# Results",
        "",
        "Generated by `suspension results` (do not edit by hand); every number and every",
        "verdict below comes from runs made by that command (`sim/findings.py`): MuJoCo",
        "runs, except the small-signal rows of section 2 (the linear model's eigenvalues).",
        "Metrics: RMS over the settled window; comfort is the ISO 2631-1 Wk-weighted RMS.",
        "",
        "## 1. The paper's road: passive against fuzzy",
        "",
        _paper_road_line(study),
        "",
        "| metric | passive | fuzzy (ideal force) | fuzzy (MR damper) |",
        "|---|---|---|---|",
    ]
    rows = [
        ("body acceleration RMS [m/s²]", "body_acc_rms", 1.0),
        ("Wk-weighted RMS [m/s²]", "body_acc_wk_rms", 1.0),
        ("pitch acceleration RMS [rad/s²]", "pitch_acc_rms", 1.0),
    ]
    for label, key, scale in rows:
        cells = " | ".join(_fmt(scale * p[n][key]) for n in VARIANTS)
        lines.append(f"| {label} | {cells} |")
    for label, key, scale in (
        ("suspension deflection RMS [mm]", "susp_defl_rms", 1e3),
        ("tyre deflection RMS [mm]", "tyre_defl_rms", 1e3),
    ):
        for corner in ("FL", "RL"):
            cells = " | ".join(_fmt(scale * p[n][key][corner]) for n in VARIANTS)
            lines.append(f"| {label} {corner} | {cells} |")
    comfort = " | ".join(p[n]["comfort"] for n in VARIANTS)
    lines += [f"| comfort (ISO 2631-1 Annex C) | {comfort} |", ""]
    lines += ["What the paper claims (section 5), and whether it holds here:", ""]
    for name, label in (("fuzzy_ideal", "ideal force"), ("fuzzy_mr", "MR damper")):
        i = imp[name]
        acc = i["body_acc_rms"]
        susp = [i["susp_defl_rms"][c] for c in ("FL", "RL")]
        tyre = [i["tyre_defl_rms"][c] for c in ("FL", "RL")]
        lines.append(
            f"* **Fuzzy, {label}.** Body acceleration {_change(acc)} than passive "
            f'("reduces the body\'s vibration acceleration": {_verdict(acc)}). '
            f"Suspension deflection {_change(susp[0])} at FL, {_change(susp[1])} at RL "
            f'("less than passive": {_verdict(min(susp))}). Tyre deflection '
            f"{_change(tyre[0])} at FL, {_change(tyre[1])} at RL "
            f'("smaller than passive": {_verdict(min(tyre))}).'
        )
    tyre_ideal = imp["fuzzy_ideal"]["tyre_defl_rms"]["FL"]
    if imp["fuzzy_ideal"]["body_acc_rms"] > 0 and tyre_ideal < 0:
        lines += [
            "",
            "The comfort is bought with the front tyres: the ideal fuzzy force that makes the",
            f"body {_change(imp['fuzzy_ideal']['body_acc_rms'])} in acceleration makes the FL tyre",
            f"deflection {_change(tyre_ideal)} (the paper itself notes the front-left tyre",
            '"changes relative to some"). It is the comfort/road-holding trade-off of any',
            "controller that isolates the body above its resonance.",
        ]
    clipped = improvement(study.paper_clipped, p["passive"])["body_acc_rms"]
    ideal_gain = imp["fuzzy_ideal"]["body_acc_rms"]
    lines += [
        "",
        "How much of that needs power: the same controller through a perfect semi-active",
        "damper (`clipped`: the force applied only where it dissipates) makes body",
        f"acceleration {_change(clipped)} than passive, against {_change(ideal_gain)} as an ideal",
        f"force and {_change(imp['fuzzy_mr']['body_acc_rms'])} through the MR damper. The rest",
        "of the ideal force's gain comes from the parts of each cycle where it pushes energy",
        "into the car, which no damper can do.",
    ]

    ss = study.flipped["small_signal"]
    s_e, s_ec = ss["slopes"]
    proj, opp = ss["project"], ss["opposite"]
    fl = study.flipped
    passive_acc = p["passive"]["body_acc_rms"]
    project_acc = p["fuzzy_ideal"]["body_acc_rms"]
    flipped_acc = fl["ideal"]["body_acc_rms"]

    def _heave(entry: Mapping[str, Any]) -> str:
        if entry["heave_hz"] is None:
            return f"none: unstable, real root {entry['max_real_root']:+.2f} 1/s"
        return f"{entry['heave_hz']:.2f}"

    lines += [
        "",
        "## 2. The opposite sign convention",
        "",
        f"The rule surface's slopes at the origin are dU/dE = {s_e:.2f} and dU/dEC = {s_ec:.2f}",
        "(normalised units). With the paper's scale factors that is, per corner, a stiffness",
        "and a damping in parallel with the passive spring and damper: negative under the",
        "project's reading (e = extension, u pushes the body up), positive under the opposite",
        "one (e = compression, which is the same table with the force negated).",
        "",
        "| | passive | project's convention | opposite convention |",
        "|---|---|---|---|",
        f"| net front corner stiffness [N/m] | {study.vehicle.k_front:.0f} | "
        f"{proj['k_net'][0]:.0f} | {opp['k_net'][0]:.0f} |",
        f"| net front corner damping [N s/m] | {study.vehicle.c_front:.0f} | "
        f"{proj['c_net'][0]:.0f} | {opp['c_net'][0]:.0f} |",
        f"| small-signal heave mode [Hz] | {ss['passive_heave_hz']:.2f} | {_heave(proj)} | "
        f"{_heave(opp)} |",
        f"| body acc. RMS on the paper's road, ideal force [m/s²] | {_fmt(passive_acc)} | "
        f"{_fmt(project_acc)} | {_fmt(flipped_acc)} |",
        f"| body acc. RMS on the paper's road, MR damper [m/s²] | {_fmt(passive_acc)} | "
        f"{_fmt(p['fuzzy_mr']['body_acc_rms'])} | {_fmt(fl['mr']['body_acc_rms'])} |",
        "",
    ]
    if project_acc < passive_acc < flipped_acc:
        lines += [
            f"Read the opposite way, the ideal controller makes body acceleration "
            f"{abs(100 * (flipped_acc / passive_acc - 1)):.0f} % higher than passive",
            "instead of lower: only the project's reading reproduces the improvement the paper",
            "reports, which is why it is kept (PAPER_NOTES, 'Sign convention').",
        ]
    else:
        lines.append("Neither reading alone reproduces the paper's reported improvement.")
    if proj["heave_hz"] is None:
        lines += [
            "",
            "Under the project's reading the small-signal car is statically unstable: the",
            "controller's negative stiffness exceeds the springs'. Only the controller's",
            f"saturation (its force is capped at {output_ceiling():.3f} of k_u) holds it;",
            "section 3 shows what that does once the road goes quiet.",
        ]

    lines += [
        "",
        "## 3. After a bump on a flat road",
        "",
        "A 5 cm, 0.5 m cosine bump at 10 m/s, 8 s; the columns describe t > 3 s, well after",
        "both axles have crossed it.",
        "",
        "| | body acc. RMS 3-5.5 s [m/s²] | 5.5-8 s [m/s²] | extension p-p 5.5-8 s [mm] | "
        "lowest mean extension 5.5-8 s [mm] | peak force [N] |",
        "|---|---|---|---|---|---|",
    ]
    for name in VARIANTS:
        b = study.bump[name]
        lines.append(
            f"| {name} | {_fmt(b['acc_rms_first_half'])} | {_fmt(b['acc_rms_second_half'])} | "
            f"{1e3 * b['ext_p2p_last']:.2f} | {b['sag_mm']:.2f} | {b['peak_force']:.0f} |"
        )
    lines += ["", *(_bump_sentence(name, study.bump) for name in ("fuzzy_ideal", "fuzzy_mr"))]

    lines += [
        "",
        "## 4. Every controller on an ISO 8608 class C road at 20 m/s",
        "",
        f"{study.iso_scenario['duration']:g} s, window {study.iso_scenario['settle']:g}-"
        f"{study.iso_scenario['duration']:g} s, independent left/right tracks, seeds "
        f"{', '.join(str(s) for s in next(iter(study.iso.values())))}; the mean over seeds. "
        "Travel and tyre load are the worst corner.",
        "",
        "| controller / damper | Wk RMS [m/s²] | vs passive | travel peak [mm] | "
        "dyn. tyre load RMS [N] | controllable force RMS [N] |",
        "|---|---|---|---|---|---|",
    ]
    base = _mean_over_seeds(study.iso["passive"])
    gains: dict[str, float] = {}
    for key, runs in study.iso.items():
        m = _mean_over_seeds(runs)
        gains[key] = 100 * (base["wk"] - m["wk"]) / base["wk"]
        lines.append(
            f"| {key} | {m['wk']:.3f} | {_change(gains[key])} | {m['travel']:.1f} | "
            f"{m['tyre']:.0f} | {m['force']:.0f} |"
        )
    ranking = sorted(gains, key=gains.get, reverse=True)
    best = ", ".join(f"{k} ({_change(gains[k])})" for k in ranking[:3])
    mr_worse = [
        k.split("/")[0]
        for k in gains
        if k.endswith("/mr") and gains[k] < 0 < gains.get(k.replace("/mr", "/clipped"), -1)
    ]
    lines += [
        "",
        f"Best comfort: {best}. `lqr` is an ideal active actuator, an upper bound no damper",
        "can reach. Skyhook, groundhook, hybrid, ADD and SH-ADD ask only for dissipative",
        "forces by construction, so their `ideal` and `clipped` rows are the same; `clipped`",
        "is what a perfect semi-active damper could do, `mr` is this project's MR damper model.",
    ]
    if mr_worse:
        lines += [
            "",
            f"Through the MR damper model, {', '.join(mr_worse)} lose their comfort gain and end",
            "up below passive. Which property of the device costs it, for skyhook on seed "
            f"{next(iter(study.iso['passive']))}:",
            "",
            "| MR device | Wk RMS [m/s²] | vs passive (same road) |",
            "|---|---|---|",
        ]
        passive_wk = next(iter(study.iso["passive"].values()))["body_acc_wk_rms"]
        ablation = {}
        for label, m in study.mr_ablation.items():
            ablation[label] = 100 * (passive_wk - m["body_acc_wk_rms"]) / passive_wk
            lines.append(f"| {label} | {m['body_acc_wk_rms']:.3f} | {_change(ablation[label])} |")
        seed0 = next(iter(study.iso["passive"]))
        clipped_wk = study.iso["skyhook/clipped"][seed0]["body_acc_wk_rms"]
        clipped_gain = 100 * (passive_wk - clipped_wk) / passive_wk
        lag = ablation["no coil lag"] - ablation["MR damper as modelled"]
        off = ablation["no off-state force"] - ablation["MR damper as modelled"]
        lines += [
            "",
            f"Removing the {1e3 * MRDamperParams().tau:g} ms coil lag gains {lag:.1f} points of "
            "comfort, removing the",
            f"off-state (zero-current) force {off:.1f}; without both the device is within",
            f"{abs(ablation['neither'] - clipped_gain):.1f} points of the "
            "perfect semi-active damper. A faster coil and a lower off-state force, not a",
            "cleverer control law, are what the MR version of every law here needs first.",
        ]
    if league_path:
        name = Path(league_path).name
        lines += [
            "",
            "## 5. League table over roads, speeds and seeds",
            "",
            f"The Dask sweep's league table (`sweeps/iso_roads.toml`) is in [{name}]({name});",
            "the command that regenerates it is given there.",
        ]
    return "\n".join(lines) + "\n"


def output_ceiling() -> float:
    """Largest normalised output of the paper's controller (centroid of the clipped PB term)."""
    grid = np.linspace(-1.0, 1.0, 61)
    return float(MamdaniFIS().evaluate(grid[:, None], grid[None, :]).max())


def _paper_road_line(study: Study) -> str:
    road, scenario = study.paper_scenario["road"], study.paper_scenario
    delay = study.vehicle.rear_delay(road["speed"])
    return (
        f"{road['amplitude']:g} m at {road['omega']:g} rad/s, {road['speed']:g} m/s, rear delayed "
        f"by (a+b)/v = {delay:.3f} s, {scenario['duration']:g} s, window "
        f"{scenario['settle']:g}-{scenario['duration']:g} s."
    )


def _mean_over_seeds(runs: Mapping[int, Mapping[str, Any]]) -> dict[str, float]:
    values = list(runs.values())
    return {
        "wk": float(np.mean([v["body_acc_wk_rms"] for v in values])),
        "travel": float(np.mean([1e3 * _max_corner(v["susp_travel_peak"]) for v in values])),
        "tyre": float(np.mean([_max_corner(v["tyre_load_rms"]) for v in values])),
        "force": float(np.mean([_max_corner(v["force_rms"]) for v in values])),
    }


def _bump_sentence(name: str, bump: Mapping[str, Mapping[str, float]]) -> str:
    b, passive = bump[name], bump["passive"]
    growing = b["acc_rms_second_half"] > 0.8 * b["acc_rms_first_half"]
    alive = b["acc_rms_second_half"] > 10 * passive["acc_rms_second_half"] + 1e-3
    if alive and growing:
        what = (
            "**self-excites**: the motion does not die out after the bump (a limit cycle, "
            "bounded by the controller's saturated output)"
        )
    elif abs(b["sag_mm"] - passive["sag_mm"]) > 1.0:
        ctl = FuzzyController.paper()
        pull = 1e3 * output_ceiling() * ctl.ku / VehicleParams.paper().k_susp  # force / spring
        what = (
            f"**sags**: it comes to rest {b['sag_mm'] - passive['sag_mm']:+.1f} mm from the "
            "passive pose. Its negative stiffness walks each corner away from equilibrium "
            "until the controller saturates, and the saturated pull then holds the corner "
            f"against its spring (at most {pull[0]:.1f} mm front, {pull[1]:.1f} mm rear)"
        )
    elif b["acc_rms_second_half"] < passive["acc_rms_second_half"]:
        what = "**settles**, and faster than the passive car"
    else:
        what = "**settles** like the passive car"
    label = (
        "ideal fuzzy controller"
        if name == "fuzzy_ideal"
        else "fuzzy controller through the MR damper"
    )
    return (
        f"* The {label} {what}. Body acc. RMS in the last 2.5 s: "
        f"{b['acc_rms_second_half']:.3g} m/s², against {passive['acc_rms_second_half']:.2g} m/s² "
        "passive."
    )


def write_results(path: str | Path = "docs/results.md", **kwargs: Any) -> Path:
    """Run every study and write the document atomically."""
    league = Path(path).parent / "league_iso_roads.md"
    study = run_studies(**kwargs)
    return write_text(
        path, render_markdown(study, league_path=str(league) if league.exists() else None)
    )
