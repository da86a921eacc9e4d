"""The text of ``docs/results.md``: :func:`compute_findings` derives every number and
verdict from a :class:`sim.findings.Study` first (a typed :class:`Findings`), then
:func:`render_markdown` writes the sections from them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.fuzzy import FuzzyController, MamdaniFIS
from models.conventions import CORNERS
from models.mr_damper import MRDamperParams
from models.params import VehicleParams
from sim.metrics import improvement
from sim.variants import VARIANTS

if TYPE_CHECKING:
    from sim.findings import Study


def _fmt(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}g}"


def _change(improvement_pct: float) -> str:
    """``+25`` (an improvement) -> ``"25.0 % lower"``; ``-40`` -> ``"40.0 % higher"``."""
    return f"{abs(improvement_pct):.1f} % {'lower' if improvement_pct >= 0 else 'higher'}"


def _change_ci(improvement_pct: float, half_width: float) -> str:
    """:func:`_change` and its 95 % interval's half-width: ``"25.0 % lower ± 2.1"``."""
    spread = "" if math.isnan(half_width) else f" ± {half_width:.1f}"
    return _change(improvement_pct) + spread


def paired_gain(runs: Mapping[int, Mapping[str, Any]], passive: Mapping[int, Mapping[str, Any]],
                metric: str = "body_acc_wk_rms") -> tuple[float, float]:  # fmt: skip
    """Mean over seeds of each seed's gain over passive on the same road, %, and the
    half-width of its 95 % confidence interval (Student's t over the seeds; NaN for
    one seed).

    Paired by seed: the road's own roughness, most of the spread between seeds,
    cancels in each seed's ratio. The seeds are independent draws of the class,
    so the interval says how far another draw of as many roads could move the
    mean (it is the spread of the roads, not of the model, which is deterministic).
    """
    return _mean_ci([_gain(passive[seed][metric], runs[seed][metric]) for seed in runs])


def paired_difference(runs: Mapping[int, Mapping[str, Any]], other: Mapping[int, Mapping[str, Any]],
                      passive: Mapping[int, Mapping[str, Any]],
                      metric: str = "body_acc_wk_rms") -> tuple[float, float]:  # fmt: skip
    """Mean over seeds of how many points ``runs`` gains over passive beyond what
    ``other`` gains on the same road, and its 95 % half-width (as :func:`paired_gain`)."""
    return _mean_ci([
        _gain(passive[seed][metric], runs[seed][metric])
        - _gain(passive[seed][metric], other[seed][metric])
        for seed in runs
    ])  # fmt: skip


def _mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """The mean and its 95 % half-width (Student's t; NaN for one value)."""
    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, math.nan
    from scipy import stats

    sem = float(np.std(values, ddof=1)) / math.sqrt(len(values))
    return mean, float(stats.t.ppf(0.975, len(values) - 1)) * sem


def _clearly(gain: float, half_width: float) -> int:
    """+1 if the interval lies above zero (lower than passive), -1 below, 0 across it
    (the sign of ``gain`` where there is no interval)."""
    if math.isnan(half_width):
        return int(np.sign(gain))
    return 1 if gain - half_width > 0 else -1 if gain + half_width < 0 else 0


def _verdict(improvement_pct: float) -> str:
    return "holds" if improvement_pct > 0 else "**does not hold**"


def _max_corner(m: Mapping[str, float]) -> float:
    return max(m[c] for c in CORNERS)


@dataclasses.dataclass(frozen=True)
class Findings:
    """Every derived number and verdict of ``docs/results.md``, computed before any text.

    Percentages are improvements over passive (positive = lower).

    Attributes:
        paper_gain: per variant (not passive), :func:`sim.metrics.improvement`
            over passive on the paper's road.
        clipped_gain: body-acceleration gain of the fuzzy controller through
            the ``clipped`` damper on the paper's road, %.
        passive_acc: passive body acceleration RMS on the paper's road, m/s^2.
        project_acc: fuzzy (ideal) under the project's sign convention, m/s^2.
        flipped_acc: fuzzy (ideal) under the opposite convention, m/s^2.
        flipped_mr_acc: fuzzy (MR) under the opposite convention, m/s^2.
        iso_means: per ``controller[/damper]`` key, the means over seeds of
            ``wk``, ``travel``, ``tyre``, ``force`` on the ISO road.
        iso_gain: per key, Wk gain over passive, % (:func:`paired_gain`: the mean
            over seeds of the gain on each seed's road).
        iso_ci: per key, the half-width of that gain's 95 % interval, points.
        ranking: keys by ``iso_gain``, best first.
        mr_worse: controllers whose ``clipped`` row gains on passive and whose ``mr``
            row is above passive beyond its 95 % interval.
        ablation_gain: per MR-device variant, skyhook's Wk gain over passive and its
            95 % half-width over the seeds (:func:`paired_gain`), % (empty unless
            ``mr_worse``).
        ablation_step: what each change of the device gains, points, with its 95 %
            half-width (:func:`paired_difference`): ``no coil lag`` and ``no
            off-state force`` over the device as modelled, ``neither`` over
            skyhook's ``clipped`` row (the perfect semi-active damper).
        replace_mr: per controller, Wk gain of its ``mr`` row with the MR damper
            replacing the passive one, %.
    """

    paper_gain: dict[str, dict[str, Any]]
    clipped_gain: float
    passive_acc: float
    project_acc: float
    flipped_acc: float
    flipped_mr_acc: float
    iso_means: dict[str, dict[str, float]]
    iso_gain: dict[str, float]
    iso_ci: dict[str, float]
    ranking: tuple[str, ...]
    mr_worse: tuple[str, ...]
    ablation_gain: dict[str, tuple[float, float]]
    ablation_step: dict[str, tuple[float, float]]
    replace_mr: dict[str, float]


def _gain(baseline: float, value: float) -> float:
    return 100 * (baseline - value) / baseline


def compute_findings(study: Study) -> Findings:
    """The numbers behind every sentence of the results document."""
    p = study.paper
    means = {key: _mean_over_seeds(runs) for key, runs in study.iso.items()}
    paired = {key: paired_gain(runs, study.iso["passive"]) for key, runs in study.iso.items()}
    gains = {key: g for key, (g, _) in paired.items()}
    mr_worse = tuple(  # clearly above passive through the MR damper, below it when clipped
        k.split("/")[0]
        for k in gains
        if k.endswith("/mr")
        and _clearly(gains[k], paired[k][1]) < 0 < gains.get(k.replace("/mr", "/clipped"), -1)
    )
    ablation, step = ablation_findings(study) if mr_worse else ({}, {})
    return Findings(
        paper_gain={name: improvement(p[name], p["passive"]) for name in p if name != "passive"},
        clipped_gain=improvement(study.paper_clipped, p["passive"])["body_acc_rms"],
        passive_acc=p["passive"]["body_acc_rms"],
        project_acc=p["fuzzy_ideal"]["body_acc_rms"],
        flipped_acc=study.flipped["ideal"]["body_acc_rms"],
        flipped_mr_acc=study.flipped["mr"]["body_acc_rms"],
        iso_means=means,
        iso_gain=gains,
        iso_ci={key: ci for key, (_, ci) in paired.items()},
        ranking=tuple(sorted(gains, key=gains.get, reverse=True)),
        mr_worse=mr_worse,
        ablation_gain=ablation,
        ablation_step=step,
        replace_mr={k.split("/")[0]: g for k, g in gains.items() if k.endswith("/mr/replace")},
    )


def ablation_findings(
    study: Study,
) -> tuple[dict[str, tuple[float, float]], dict[str, tuple[float, float]]]:
    """:attr:`Findings.ablation_gain` and :attr:`Findings.ablation_step` of ``study``."""
    passive, runs = study.iso["passive"], study.mr_ablation
    gain = {label: paired_gain(r, passive) for label, r in runs.items()}
    modelled = runs["MR damper as modelled"]
    step = {
        "no coil lag": paired_difference(runs["no coil lag"], modelled, passive),
        "no off-state force": paired_difference(runs["no off-state force"], modelled, passive),
        "neither": paired_difference(runs["neither"], study.iso["skyhook/clipped"], passive),
    }
    return gain, step


def render_markdown(study: Study, *, league_path: str | None = None) -> str:
    """The results document: :func:`compute_findings` first, then the text from it."""
    found = compute_findings(study)
    lines = [
        *_paper_section(study, found),
        *_sign_section(study, found),
        *_bump_section(study),
        *_iso_section(study, found),
        *_league_section(league_path),
        *_validity_section(study),
    ]
    return "\n".join(lines) + "\n"


def _software_line() -> str:
    """Which Python and numerical libraries made the numbers
    (:func:`sim.resources.software_label`)."""
    from sim.resources import software_label

    return f"Made with {software_label()}."


def _paper_section(study: Study, found: Findings) -> list[str]:
    p = study.paper
    imp = found.paper_gain
    lines = [
        "# Results",
        "",
        "Generated by `suspension results` (do not edit by hand); every number and every",
        "verdict below comes from runs made by that command (`sim/findings.py`): MuJoCo",
        "runs, except the small-signal rows of section 2 (the linear model's eigenvalues).",
        "Metrics: RMS over the settled window; comfort is the ISO 2631-1 Wk-weighted RMS.",
        _software_line(),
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
    lines += [
        "",
        "How much of that needs power: the same controller through a perfect semi-active",
        "damper (`clipped`: the force applied only where it dissipates) makes body",
        f"acceleration {_change(found.clipped_gain)} than passive, against "
        f"{_change(imp['fuzzy_ideal']['body_acc_rms'])} as an ideal",
        f"force and {_change(imp['fuzzy_mr']['body_acc_rms'])} through the MR damper. The rest",
        "of the ideal force's gain comes from the parts of each cycle where it pushes energy",
        "into the car, which no damper can do.",
    ]
    return lines


def _heave(entry: Mapping[str, Any]) -> str:
    if entry["heave_hz"] is None:
        return f"none: unstable, real root {entry['max_real_root']:+.2f} 1/s"
    return f"{entry['heave_hz']:.2f}"


def _sign_section(study: Study, found: Findings) -> list[str]:
    ss = study.flipped["small_signal"]
    s_e, s_ec = ss["slopes"]
    proj, opp = ss["project"], ss["opposite"]
    passive_acc, project_acc, flipped_acc = found.passive_acc, found.project_acc, found.flipped_acc
    lines = [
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
        f"{_fmt(study.paper['fuzzy_mr']['body_acc_rms'])} | {_fmt(found.flipped_mr_acc)} |",
        "",
    ]
    if project_acc < passive_acc < flipped_acc:
        lines += [
            f"Read the opposite way, the ideal controller makes body acceleration "
            f"{abs(100 * (flipped_acc / passive_acc - 1)):.0f} % higher than passive",
            "instead of lower: only the project's reading reproduces the improvement the paper",
            "reports, which is why it is kept (docs/paper.md, 'The sign convention of the "
            "fuzzy controller').",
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
    return lines


def _bump_section(study: Study) -> list[str]:
    lines = [
        "",
        "## 3. After a bump on a flat road",
        "",
        "A 5 cm, 0.5 m cosine bump at 10 m/s, 8 s; the columns describe t > 3 s, well after",
        "both axles have crossed it, but for the last: the share of the whole run that the",
        "worst wheel spent off the road (on the bump itself).",
        "",
        "| | body acc. RMS 3-5.5 s [m/s²] | 5.5-8 s [m/s²] | extension p-p 5.5-8 s [mm] | "
        "lowest mean extension 5.5-8 s [mm] | peak force 3-8 s [N] | wheel off road "
        "[% of run] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in VARIANTS:
        b = study.bump[name]
        lines.append(
            f"| {name} | {_fmt(b['acc_rms_first_half'])} | {_fmt(b['acc_rms_second_half'])} | "
            f"{1e3 * b['ext_p2p_last']:.2f} | {b['sag_mm']:.2f} | {b['peak_force']:.0f} | "
            f"{b['off_road_pct']:.1f} |"
        )
    return [*lines, "", *(_bump_sentence(name, study.bump) for name in ("fuzzy_ideal", "fuzzy_mr"))]


def _iso_section(study: Study, found: Findings) -> list[str]:
    gains, ci = found.iso_gain, found.iso_ci
    seeds = list(next(iter(study.iso.values())))
    lines = [
        "",
        "## 4. Every controller on an ISO 8608 class C road at 20 m/s",
        "",
        f"{study.iso_scenario['duration']:g} s, window {study.iso_scenario['settle']:g}-"
        f"{study.iso_scenario['duration']:g} s, independent left/right tracks, seeds "
        f"{', '.join(str(s) for s in seeds)}; each column is the mean over the "
        f'{len(seeds)} roads. "vs passive" is the mean of each road\'s Wk gain against '
        "passive on the same road, ± the half-width of its 95 % confidence interval over "
        "the roads (Student's t): how far another draw of as many class C roads could "
        "move it. Travel and tyre load are the worst corner.",
        "",
        "| controller / damper | Wk RMS [m/s²] | vs passive (95 % CI) | travel peak [mm] | "
        "dyn. tyre load RMS [N] | controllable force RMS [N] | tyre off road [%] | "
        "at a stop [%] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, m in found.iso_means.items():
        lines.append(
            f"| {key} | {m['wk']:.3f} | {_change_ci(gains[key], ci[key])} | {m['travel']:.1f} | "
            f"{m['tyre']:.0f} | {m['force']:.0f} | {m['off_road']:.1f} | {m['stop']:.1f} |"
        )
    best = ", ".join(f"{k} ({_change_ci(gains[k], ci[k])})" for k in found.ranking[:3])
    lines += [
        "",
        f"Best comfort: {best}. `lqr` is an ideal active actuator, an upper bound no damper",
        "can reach. Skyhook, groundhook, hybrid, ADD and SH-ADD ask only for dissipative",
        "forces by construction, so their `ideal` and `clipped` rows are the same; `clipped`",
        "is what a perfect semi-active damper could do, `mr` is this project's MR damper model.",
        "Rows ending `/replace` have no passive damper: the controlled damper is the only one",
        '(docs/paper.md, "Damper topology"; the MR device sized for it). Every row is',
        "compared with the paper's passive car. The last two columns are the worst corner's",
        "share of the window with a wheel in the air and with the suspension beyond a stop.",
    ]
    if found.mr_worse:
        lines += _ablation_lines(study, found)
    lines += _replace_lines(found)
    return lines


def _replace_lines(found: Findings) -> list[str]:
    """What changes once the MR damper replaces the passive one."""
    if not found.replace_mr:
        return []
    ci = found.iso_ci
    side = {c: _clearly(g, ci[f"{c}/mr/replace"]) for c, g in found.replace_mr.items()}
    beats = [c for c, s in side.items() if s > 0]
    level = [c for c, s in side.items() if s == 0]
    verdict = (
        f"{', '.join(beats)} beat{'s' if len(beats) == 1 else ''} passive through the MR "
        "damper beyond the roads' spread"
        if beats
        else "no law beats passive through the MR damper beyond the roads' spread"
    )
    if level:
        one = len(level) == 1
        verdict += (
            f"; {', '.join(level)} {'is' if one else 'are'} within it "
            f"({'its interval spans' if one else 'their intervals span'} zero)"
        )
    lines = [
        "",
        "**Once the MR damper replaces the passive one**, " + verdict + ". Wk RMS against "
        "the paper's passive car, the mean of each road's gain ± its 95 % interval:",
        "",
        "| controller | MR, parallel | MR, replace | clipped, replace |",
        "|---|---|---|---|",
    ]
    for c in found.replace_mr:
        cells = [
            _change_ci(found.iso_gain[key], ci[key]) if key in found.iso_gain else "-"
            for key in (f"{c}/mr", f"{c}/mr/replace", f"{c}/clipped/replace")
        ]
        lines.append(f"| {c} | {' | '.join(cells)} |")
    return lines


def _ablation_lines(study: Study, found: Findings) -> list[str]:
    one = len(found.mr_worse) == 1
    n = len(study.iso["passive"])
    lines = [
        "",
        f"Through the MR damper model, {', '.join(found.mr_worse)} "
        f"{'loses its' if one else 'lose their'} comfort gain and "
        f"end{'s' if one else ''} up below passive, beyond the roads' spread. Which "
        f"property of the device costs it, for skyhook on the same {n} roads:",
        "",
        "| MR device | Wk RMS [m/s²] | vs passive (95 % CI) |",
        "|---|---|---|",
    ]
    for label, runs in study.mr_ablation.items():
        wk = float(np.mean([m["body_acc_wk_rms"] for m in runs.values()]))
        lines.append(f"| {label} | {wk:.3f} | {_change_ci(*found.ablation_gain[label])} |")

    def points(key: str) -> str:
        mean, half = found.ablation_step[key]
        mean = round(mean, 1) + 0.0  # -0.04 reads 0.0, not -0.0
        return f"{mean:.1f}" + ("" if math.isnan(half) else f" ± {half:.1f}")

    lines += [
        "",
        f"Road by road, removing the {1e3 * MRDamperParams().tau:g} ms coil lag gains "
        f"{points('no coil lag')} points of comfort on average, removing the off-state "
        f"(zero-current) force {points('no off-state force')}; without both, the device's "
        "gain differs from the perfect semi-active damper's (`skyhook/clipped`) by "
        f"{points('neither')} points. A faster coil and a lower off-state force, not a "
        "cleverer control law, are what the MR version of every law here needs first.",
    ]
    return lines


def _league_section(league_path: str | None) -> list[str]:
    if not league_path:
        return []
    name = Path(league_path).name
    return [
        "",
        "## 5. League table over roads, speeds and seeds",
        "",
        f"The Dask sweep's league table (`sweeps/iso_roads.toml`) is in [{name}]({name});",
        "the command that regenerates it is given there.",
    ]


def _validity_section(study: Study) -> list[str]:
    if study.validity is None:
        return []
    from sim.findings import VALIDITY_FIGURE
    from sim.validity import validity_markdown

    text = validity_markdown(study.validity, figure=VALIDITY_FIGURE)
    return ["", text.replace("## Where", "## 6. Where", 1).rstrip("\n")]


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
        "off_road": float(np.mean([100 * _max_corner(v["tyre_off_road"]) for v in values])),
        "stop": float(np.mean([100 * _max_corner(v["stop_contact"]) for v in values])),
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


__all__ = ["Findings", "compute_findings", "output_ceiling", "paired_gain", "render_markdown"]
