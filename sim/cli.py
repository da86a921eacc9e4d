"""The ``suspension`` command line.

Every user error (bad file, unknown key, invalid value) becomes one line on
stderr naming the problem and exit status 2; a failure while running (a
diverging simulation, a missing render driver) exits 1; ``reproduce`` exits 3
when everything but the video was written; Ctrl-C exits 130. No traceback
reaches the user.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.runner import SimulationDiverged

EXIT_USAGE = 2
EXIT_FAILURE = 1
EXIT_NO_VIDEO = 3
"""``reproduce``: everything was written except the video (no OpenGL driver)."""


def _load_vehicle(path: str | None) -> VehicleParams:
    return VehicleParams.paper() if path is None else VehicleParams.from_toml(path)


def _cmd_modes(args: argparse.Namespace) -> int:
    from sim.mujoco_engine import mujoco_modes

    params = _load_vehicle(args.vehicle)
    linear = FullCarLinear(params).modes()
    engine = mujoco_modes(params)
    if args.json:
        print(
            json.dumps(
                {"linear": [m.as_dict() for m in linear], "mujoco": [m.as_dict() for m in engine]}
            )
        )
        return 0
    print(f"{'mode':<20}{'linear f [Hz]':>14}{'zeta':>8}  |{'MuJoCo f [Hz]':>14}{'zeta':>8}")
    for lin_mode, mj_mode in zip(linear, engine, strict=True):
        label = lin_mode.label if lin_mode.label == mj_mode.label else f"{lin_mode.label}*"
        print(
            f"{label:<20}{lin_mode.freq_hz:>14.4f}{lin_mode.damping_ratio:>8.4f}  |"
            f"{mj_mode.freq_hz:>14.4f}{mj_mode.damping_ratio:>8.4f}"
        )
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _cmd_reproduce(args: argparse.Namespace) -> int:
    """Figures, metrics and trajectories, then the video unless ``--no-video``.

    Returns 0, or :data:`EXIT_NO_VIDEO` (3) when the video could not be
    rendered (no OpenGL driver); every other output is written by then.
    """
    from sim.reproduce import reproduce, summary

    doc, runs = reproduce(args.out, duration=args.duration, show_progress=not args.quiet)
    print(summary(doc))
    print(
        f"wrote {args.out}/ (fig6-8 PNG, metrics.json, metrics.md, trajectories) "
        f"in {doc['wall_time_s']:.1f} s"
    )
    if args.no_video:
        return 0
    from sim.render import VIDEO_NAME, RenderUnavailable, comparison_runs, render_video

    try:
        stats = render_video(
            comparison_runs(runs), Path(args.out) / VIDEO_NAME, show_progress=not args.quiet
        )
    except RenderUnavailable as exc:
        print(f"suspension: error: video not written: {exc}", file=sys.stderr)
        return EXIT_NO_VIDEO
    print(stats.summary())
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    """A video of a saved run, a ``reproduce`` folder or a scenario; exit 1 without a GL driver."""
    from sim.render import (
        RenderUnavailable,
        VideoOptions,
        check_video_path,
        load_runs,
        render_video,
    )

    options = VideoOptions(
        width=args.width,
        height=args.height,
        fps=args.fps,
        exaggerate=args.exaggerate,
        camera=args.camera,
    )
    check_video_path(args.out)  # before a scenario is simulated
    try:
        runs = load_runs(args.source)
        stats = render_video(runs, args.out, options, show_progress=not args.quiet)
    except RenderUnavailable as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    print(stats.summary())
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from sim.metrics import trajectory_metrics
    from sim.outputs import write_json
    from sim.plots import overview_figure
    from sim.scenario import Scenario, simulate

    scenario = Scenario.from_toml(args.scenario)  # validated before anything is written
    if args.engine is not None:
        scenario = scenario.replace(engine=args.engine)
    traj = simulate(scenario)
    metrics = trajectory_metrics(traj, settle=scenario.settle)
    out = Path(args.out)
    traj.save(out / "trajectory.npz")
    write_json(out / "metrics.json", {"scenario": scenario.describe(), "metrics": metrics})
    overview_figure(traj, out / "overview.png")
    print(
        f"{scenario.name}: body acc RMS {metrics['body_acc_rms']:.3f} m/s², "
        f"Wk {metrics['body_acc_wk_rms']:.3f} m/s² ({metrics['comfort']}); wrote {out}/"
    )
    return 0


def _cmd_results(args: argparse.Namespace) -> int:
    from sim.findings import write_results

    path = write_results(args.out)
    print(f"wrote {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from sim.sweep import SweepInterrupted, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)  # every case is validated before any runs
    try:
        report = run_sweep(
            sweep,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            show_progress=not args.quiet,
            league_md=args.league_md,
        )
    except SweepInterrupted as exc:
        print(f"suspension: {exc}", file=sys.stderr)
        return 130
    print(report.summary())
    if report.failed:
        print(
            f"suspension: error: {report.failed} of {report.total} cases failed (status and "
            f"error in {report.out_dir}/results.parquet); rerun the command to retry them",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from sim.tune import TuneInterrupted, load_tune, run_tune

    tune = load_tune(args.tune)  # the whole file is checked before anything runs
    try:
        report = run_tune(
            tune,
            args.out,
            trials=args.trials,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            show_progress=not args.quiet,
        )
    except TuneInterrupted as exc:
        print(f"suspension: {exc}", file=sys.stderr)
        return 130
    print(report.summary())
    if args.tuning_md or args.league_md:
        from sim.tune.docs import write_docs

        for path in write_docs(args.out, tuning_md=args.tuning_md, league_md=args.league_md):
            print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``suspension`` and its sub-commands."""
    parser = argparse.ArgumentParser(
        prog="suspension",
        description="Semi-active full-car suspension: MuJoCo, the linear model, fuzzy control.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    modes = sub.add_parser("modes", help="the seven vibration modes from both engines")
    modes.add_argument("--vehicle", metavar="FILE.toml", help="vehicle parameter overrides")
    modes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    modes.set_defaults(func=_cmd_modes)

    rep = sub.add_parser("reproduce", help="the paper's experiment: Figures 6-8 and metrics")
    rep.add_argument("--out", default="renders/paper", help="output folder (default renders/paper)")
    rep.add_argument("--duration", type=_positive_float, default=10.0, help="seconds (default 10)")
    rep.add_argument(
        "--no-video",
        action="store_true",
        help="skip the video passive_vs_fuzzy.mp4 (without it, exit status 3 means "
        "everything but the video was written: no OpenGL driver)",
    )
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    rep.set_defaults(func=_cmd_reproduce)

    from models.mjcf import NAMES

    ren = sub.add_parser(
        "render",
        help="a video of a saved run (.npz), a reproduce folder (three panels) or a scenario",
        description="Render recorded runs off-screen (MUJOCO_GL, default egl) to an H.264 "
        "video: one panel per run over a strip chart of body acceleration. "
        "Exit status 1: no OpenGL driver could be loaded.",
    )
    ren.add_argument("source", metavar="RESULT_OR_SCENARIO", help=".npz, .toml or a folder")
    ren.add_argument("--out", required=True, metavar="FILE.mp4", help="the video to write")
    ren.add_argument("--width", type=int, help="pixels, even (default 1280, one panel 960)")
    ren.add_argument("--height", type=int, default=540, help="pixels, even (default 540)")
    ren.add_argument("--fps", type=_positive_float, default=30.0, help="(default 30)")
    ren.add_argument(
        "--exaggerate",
        type=_positive_float,
        default=1.0,
        help="scale vertical motion visually (default 1: the physics; noted on the video)",
    )
    ren.add_argument("--camera", choices=NAMES.cameras, default="chase", help="(default chase)")
    ren.add_argument("--quiet", action="store_true", help="no progress bar")
    ren.set_defaults(func=_cmd_render)

    simulate = sub.add_parser("simulate", help="run one scenario file")
    simulate.add_argument("scenario", metavar="SCENARIO.toml")
    simulate.add_argument("--out", required=True, help="output folder")
    simulate.add_argument("--engine", choices=("mujoco", "linear"), help="override the engine")
    simulate.set_defaults(func=_cmd_simulate)

    results = sub.add_parser("results", help="regenerate docs/results.md from fresh runs")
    results.add_argument("--out", default="docs/results.md", help="(default docs/results.md)")
    results.set_defaults(func=_cmd_results)
    sweep = sub.add_parser("sweep", help="a grid of cases on Dask: results table and league")
    sweep.add_argument("sweep", metavar="SWEEP.toml")
    sweep.add_argument("--out", required=True, help="output folder (reruns skip completed cases)")
    where = sweep.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="local worker processes (default one per core; 0: no Dask)"
    )
    where.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask cluster")
    sweep.add_argument("--force", action="store_true", help="recompute completed cases too")
    sweep.add_argument("--league-md", metavar="PATH", help="also write the league table here")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(func=_cmd_sweep)

    tune = sub.add_parser("tune", help="tune controllers on Optuna and Dask: fronts and picks")
    tune.add_argument("tune", metavar="TUNE.toml")
    tune.add_argument("--out", required=True, help="study folder (a rerun continues the study)")
    tune.add_argument("--trials", type=int, help="trials per controller (default the file's)")
    where = tune.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="local worker processes (default one per core; 0: no Dask)"
    )
    where.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask cluster")
    tune.add_argument("--force", action="store_true", help="delete the folder's study first")
    tune.add_argument("--tuning-md", metavar="PATH", help="splice tuning.md into this document")
    tune.add_argument("--league-md", metavar="PATH", help="also write the tuned league here")
    tune.add_argument("--quiet", action="store_true", help="no progress bar")
    tune.set_defaults(func=_cmd_tune)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``suspension`` console script; returns the exit status."""
    from sim.render.gl import select_backend

    select_backend()  # MUJOCO_GL (default egl) before anything imports mujoco
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except SimulationDiverged as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except (ValueError, OSError) as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("suspension: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
