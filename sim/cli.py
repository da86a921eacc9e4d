"""The ``suspension`` command line.

Every user error (:class:`models.errors.UserError`: bad file, unknown key,
invalid value) becomes one line on stderr naming the problem and exit status
2; a failure while running (a diverging simulation, a missing render driver,
a file system or a scheduler that refuses) exits 1 with one line;
``reproduce`` exits 3 when everything but the video was written; Ctrl-C
exits 130. Any other exception is a bug: its traceback is printed and the
exit status is 1.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import NoReturn

from models.errors import UserError
from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.forked import WorkerLost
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


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def _trial_count(text: str) -> int:
    """``--trials``: as the tune file's ``trials``, 1 to 100,000."""
    from sim.tune.schema import MAX_TRIALS

    value = _positive_int(text)
    if value > MAX_TRIALS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_TRIALS:,}, got {text}")
    return value


REPRODUCE_FILES = (
    "metrics.json",
    "metrics.md",
    "fig6_suspension_deflection.png",
    "fig7_tyre_deflection.png",
    "fig8_body_acceleration.png",
)
"""Files ``reproduce`` writes into its ``--out`` folder, besides a trajectory per variant."""


def _cmd_reproduce(args: argparse.Namespace) -> int:
    """Figures, metrics and trajectories, then the video unless ``--no-video``.

    Returns 0, or :data:`EXIT_NO_VIDEO` (3) when the video could not be
    rendered (no OpenGL driver); every other output is written by then. A
    video an earlier run left in the folder shows that run's data: once the
    data is replaced, it is replaced too or, where no new one is rendered
    (``--no-video``, no driver, an error), removed, and the output says so.
    """
    from sim.outputs import check_output_folder, terminate_as_exit
    from sim.render import VIDEO_NAME  # the name only: sim.render.video is the renderer
    from sim.reproduce import VARIANTS, check_duration, reproduce, summary

    terminate_as_exit()
    check_duration(args.duration)
    runs = tuple(f"{name}.npz" for name in VARIANTS)
    if args.no_video:
        video: tuple[str, ...] = ()
    else:  # only then: sim.render imports the renderer, SciPy and matplotlib
        from sim.render import RenderUnavailable, comparison_runs, render_video

        video = (VIDEO_NAME,)
    check_output_folder(args.out, files=(*REPRODUCE_FILES, *runs, *video))
    doc, runs = reproduce(
        args.out, duration=args.duration, show_progress=not args.quiet, jobs=args.jobs
    )
    print(summary(doc))
    print(
        f"wrote {args.out}/ (fig6-8 PNG, metrics.json, metrics.md, trajectories) "
        f"in {doc['wall_time_s']:.1f} s"
    )
    video_path = Path(args.out) / VIDEO_NAME

    def remove_earlier_video() -> str:
        """Remove the video an earlier run left (none is rendered yet); what to say of it."""
        if not video_path.is_file():
            return ""
        video_path.unlink(missing_ok=True)
        return f"removed the earlier run's {video_path}: it showed the data now replaced"

    if args.no_video:
        removed = remove_earlier_video()
        if removed:
            print(removed)
        return 0
    try:
        stats = render_video(comparison_runs(runs), video_path, show_progress=not args.quiet)
    except RenderUnavailable as exc:
        removed = remove_earlier_video()
        note = f"; {removed}" if removed else ""
        print(f"suspension: error: video not written: {exc}{note}", file=sys.stderr)
        return EXIT_NO_VIDEO
    except BaseException:  # a full disk, Ctrl-C: no video of other data left either
        remove_earlier_video()
        raise
    print(stats.summary())
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    """A video of a saved run, a ``reproduce`` folder or a scenario; exit 1 without a GL driver."""
    from sim.outputs import terminate_as_exit
    from sim.render import (
        RenderUnavailable,
        VideoOptions,
        check_video_path,
        load_runs,
        render_video,
    )

    terminate_as_exit()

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


def _cmd_view(args: argparse.Namespace) -> int:
    """The interactive viewer on a saved run or a scenario; exit 1 without a display."""
    from sim.render import RenderUnavailable, prepare_runs
    from sim.render.viewer import NoDisplay, check_display, check_options, view

    check_options(speed=args.speed, frames=args.frames, screenshot=args.screenshot)
    if args.screenshot is not None:
        from sim.outputs import check_output_file

        check_output_file(args.screenshot, what="screenshot file")
    prepared = prepare_runs(args.source)  # bad input is exit 2 with or without a display
    if prepared.count > 1:
        raise UserError(f"{args.source!r} holds {prepared.count} runs: view one of its .npz files")
    try:
        check_display()  # before a scenario is simulated
        runs = prepared.load()
        stats = view(
            runs[0][1],
            speed=args.speed,
            frames=args.frames,
            screenshot=args.screenshot,
            camera=args.camera,
        )
    except (NoDisplay, RenderUnavailable) as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    shot = f"; wrote {stats.screenshot}" if stats.screenshot else ""
    print(f"viewed {stats.frames} frames (last: frame {stats.last_frame}){shot}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from sim.metrics import trajectory_metrics, validity_warning
    from sim.outputs import check_output_folder, output_set, terminate_as_exit, write_json
    from sim.plots import overview_figure
    from sim.resources import software_versions
    from sim.scenario import Scenario, simulate

    terminate_as_exit()
    out = check_output_folder(args.out, files=SIMULATE_FILES)
    scenario = Scenario.from_toml(args.scenario)  # validated before anything is written
    if args.engine is not None:
        scenario = scenario.replace(engine=args.engine)
    with _run_progress("simulate"):
        traj = simulate(scenario)
    metrics = trajectory_metrics(traj, settle=scenario.settle)
    warning = validity_warning(traj, metrics)  # flagged beside the numbers, then explained
    note = "outside the linear model's validity" if warning else ""
    flag = f" [{note}]" if note else ""
    with output_set():  # the three files of this run, or the old ones: never a mix
        traj.save(out / "trajectory.npz")
        doc = {"scenario": scenario.describe(), "metrics": metrics.as_dict()}
        write_json(out / "metrics.json", doc | {"software": software_versions()})
        overview_figure(traj, out / "overview.png", note=note)
    print(
        f"{scenario.name}: body acc RMS {metrics['body_acc_rms']:.3f} m/s², "
        f"Wk {metrics['body_acc_wk_rms']:.3f} m/s² ({metrics['comfort']}){flag}; wrote {out}/"
    )
    if warning:
        print(f"suspension: {warning}", file=sys.stderr)
    return 0


SIMULATE_FILES = ("trajectory.npz", "metrics.json", "overview.png")
"""What ``simulate`` writes into its ``--out`` folder."""


@contextlib.contextmanager
def _run_progress(title: str) -> Iterator[None]:
    """A progress bar of the run's steps on a terminal (nothing elsewhere)."""
    from sim.progress import Progress
    from sim.runner import reporting_progress

    if not sys.stderr.isatty():
        yield
        return
    bar: list[Progress] = []

    def report(k: int, n: int) -> None:
        if not bar:
            bar.append(Progress(n, title))
        bar[0].advance(f"step {k:,}", count=k - bar[0].done)

    with reporting_progress(report):
        yield
    if bar:
        bar[0].advance("done", count=bar[0].total - bar[0].done)


def _cmd_results(args: argparse.Namespace) -> int:
    from sim.findings import write_results
    from sim.outputs import check_output_file, terminate_as_exit

    terminate_as_exit()
    check_output_file(args.out, what="results file")
    path = write_results(args.out)
    print(f"wrote {path}")
    return 0


SWEEP_FILES = ("results.parquet", "league.md", "league.png")
"""The files ``sweep`` writes into its ``--out`` folder (beside ``cases/``)."""


def _cmd_sweep(args: argparse.Namespace) -> int:
    from sim.outputs import check_output_folder, terminate_as_exit
    from sim.sweep import (
        SchedulerLost,
        SweepInterrupted,
        check_scheduler,
        check_workers,
        load_sweep,
        run_sweep,
    )
    from sim.sweep.league import check_league_target

    terminate_as_exit()
    check_workers(args.workers)
    check_scheduler(args.scheduler)
    check_output_folder(args.out, files=SWEEP_FILES)
    if args.league_md is not None:
        check_league_target(args.league_md)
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
    except SchedulerLost as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    print(report.summary())
    if report.failed:
        print(
            f"suspension: error: {report.failed} of {report.total} cases failed (status and "
            f"error in {report.out_dir}/results.parquet); rerun the command to retry them",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return 0


def _float_list(text: str) -> list[float]:
    parts = [part.strip() for part in text.split(",")]
    if not any(parts):  # '' silently meant the defaults
        raise argparse.ArgumentTypeError("an empty list: give comma-separated numbers")
    if "" in parts:  # '1,,2' silently dropped the gap
        raise argparse.ArgumentTypeError(
            f"an empty entry in {text!r} (two commas, or one at an end)"
        )
    try:
        return [float(part) for part in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from None


def _refuse_replacing(
    out: Path, *, force: bool, what: str, why: str, ours: Callable[[Path], bool] | None = None
) -> None:
    """Refuse to replace an existing ``--out`` file this command did not write (by
    ``ours``; any file without it) unless ``--force``.

    Raises:
        UserError: ``"<what> '<out>' exists (<why>): give another --out, or --force ..."``.
    """
    if force or not (out.exists() or out.is_symlink()) or (ours is not None and ours(out)):
        return
    raise UserError(
        f"{what} {str(out)!r} exists ({why}): give another --out, or --force to replace it"
    )


def _fitted_device(path: Path) -> bool:
    """Whether ``path`` is a device file a fit wrote (it has a ``[fit]`` table)."""
    from models.device import load_device

    try:
        return load_device(path).fit is not None
    except UserError:
        return False


def _cmd_fit_damper(args: argparse.Namespace) -> int:
    """Fit a device model to rig CSV; write the device file and loop plots."""
    from sim.fit_damper import check_device_target, fit_damper
    from sim.outputs import check_output_file

    check_output_file(args.out, what="device file")  # and its plots beside it
    check_device_target(args.out)  # a CSV given as --out: its suffix, before "exists"
    why = "not written by fit-damper: no [fit] table"
    _refuse_replacing(Path(args.out), force=args.force, what="device file", why=why,
                      ours=_fitted_device)  # fmt: skip
    summary = fit_damper(
        args.data, model=args.model, out=args.out, validate=args.validate, lag=args.lag
    )
    if args.json:
        print(json.dumps(summary))
        return 0
    line = (
        f"{summary['model']}: RMS error {summary['fit_rms_n']:.3g} N "
        f"({100 * summary['fit_rms_rel']:.2f} % of the RMS force) on {summary['samples']} samples"
    )
    if summary["validate_rms_rel"] is not None:
        line += (
            f"; on {args.validate}: {summary['validate_rms_n']:.3g} N "
            f"({100 * summary['validate_rms_rel']:.2f} %)"
        )
    print(f"{line}; fit {summary['fit_seconds']:.1f} s; wrote {args.out} and "
          f"{', '.join(summary['plots'])}")  # fmt: skip
    return 0


def _cmd_rig(args: argparse.Namespace) -> int:
    """A synthetic test rig: CSV of sinusoidal tests of a device model."""
    from models.device import load_device
    from models.mr_damper import MRDamperParams, SpencerParams
    from sim.outputs import check_output_file
    from sim.rig import DEFAULT_AMPLITUDES, DEFAULT_FREQUENCIES, rig_records, write_csv

    check_output_file(args.out, what="rig CSV file")
    # A CSV in this format may be measured rig data, which nothing could bring back.
    _refuse_replacing(Path(args.out), force=args.force, what="rig CSV file",
                      why="it may be measured data")  # fmt: skip
    level_max = None  # the device's own (rig_records)
    if args.device is not None:
        device = load_device(args.device)
        params, input_name, level_max = device.params, device.input, device.u_max
    elif args.model == "bouc-wen":
        params, input_name = SpencerParams.published(), "voltage"
    else:
        params, input_name = MRDamperParams(), "current"
    records, _ = rig_records(
        params,
        frequencies=DEFAULT_FREQUENCIES if args.frequencies is None else args.frequencies,
        amplitudes=DEFAULT_AMPLITUDES if args.amplitudes is None else args.amplitudes,
        levels=args.levels,
        level_max=level_max,
        cycles=args.cycles,
        sample_rate=args.rate,
        noise=args.noise,
        displacement_noise=args.displacement_noise,
        seed=args.seed,
    )
    write_csv(args.out, records, level_name=input_name, velocity=not args.no_velocity)
    samples = sum(len(r.t) for r in records)
    print(f"wrote {args.out}: {len(records)} records, {samples} samples")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from sim.outputs import check_output_file, check_output_folder
    from sim.sweep import check_scheduler
    from sim.sweep.league import check_league_target
    from sim.tune import TuneInterrupted, load_tune, run_tune
    from sim.tune.docs import check_tuning_target

    check_scheduler(args.scheduler)
    check_output_folder(args.out, what="study folder")
    if args.tuning_md is not None:  # before the study runs, not after
        check_output_file(args.tuning_md, what="--tuning-md file")
        check_tuning_target(args.tuning_md)
    if args.league_md is not None:
        check_league_target(args.league_md)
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


def _add_cluster_options(parser: argparse.ArgumentParser) -> None:
    """``--workers N | --scheduler ADDR``: where ``sweep`` and ``tune`` run their cases."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="local worker processes (default one per core; 0: no Dask)"
    )
    where.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask cluster")


class _OneLineParser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line naming the command (no usage block), exit 2;
    its sub-command parsers are of the same class."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``suspension`` and its sub-commands."""
    parser = _OneLineParser(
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
    rep.add_argument(
        "--jobs",
        type=_positive_int,
        metavar="N",
        help="processes (default min(2, cores)): N - 1 forked workers run simulations while "
        "this one imports the plotting libraries and draws the figures; 1 runs everything "
        "in this process; the outputs are the same bit for bit (but for wall_time_s)",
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

    viewer = sub.add_parser(
        "view",
        help="replay a saved run (.npz) or a scenario in the interactive MuJoCo viewer",
        description="The MuJoCo viewer (GLFW: needs a display) replaying a run in the render "
        "scene; space pauses, backspace restarts. Exit status 1: no display.",
    )
    viewer.add_argument("source", metavar="RESULT_OR_SCENARIO", help=".npz or .toml")
    viewer.add_argument("--speed", type=_positive_float, default=1.0, help="(default 1: real time)")
    viewer.add_argument("--frames", type=int, metavar="N", help="play N frames (30 fps) and exit")
    viewer.add_argument("--screenshot", metavar="FILE.png", help="write the last frame shown")
    viewer.add_argument("--camera", choices=NAMES.cameras, default="chase", help="(default chase)")
    viewer.set_defaults(func=_cmd_view)

    simulate = sub.add_parser("simulate", help="run one scenario file")
    simulate.add_argument("scenario", metavar="SCENARIO.toml")
    simulate.add_argument("--out", required=True, help="output folder")
    simulate.add_argument(
        "--engine", choices=("mujoco", "linear", "lumped"), help="override the engine"
    )
    simulate.set_defaults(func=_cmd_simulate)

    results = sub.add_parser("results", help="regenerate docs/results.md from fresh runs")
    results.add_argument("--out", default="docs/results.md", help="(default docs/results.md)")
    results.set_defaults(func=_cmd_results)
    sweep = sub.add_parser("sweep", help="a grid of cases on Dask: results table and league")
    sweep.add_argument("sweep", metavar="SWEEP.toml")
    sweep.add_argument("--out", required=True, help="output folder (reruns skip completed cases)")
    _add_cluster_options(sweep)
    sweep.add_argument("--force", action="store_true", help="recompute completed cases too")
    sweep.add_argument("--league-md", metavar="PATH", help="also write the league table here")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(func=_cmd_sweep)

    fitd = sub.add_parser(
        "fit-damper",
        help="fit the MR damper model to test-rig force data (docs/dampers.md)",
        description="Least-squares fit of a device model to CSV columns time, displacement, "
        "force, current or voltage (velocity, record optional). Writes DEVICE.toml and "
        "<stem>_fit.png (and <stem>_validate.png) beside it. Bad data: one line, exit 2.",
    )
    fitd.add_argument("data", metavar="DATA.csv")
    fitd.add_argument("--model", choices=("algebraic", "bouc-wen"), required=True)
    fitd.add_argument("--out", required=True, metavar="DEVICE.toml")
    fitd.add_argument("--validate", metavar="OTHER.csv", help="measure the fit on other data")
    fitd.add_argument(
        "--lag",
        type=float,
        help="user-set dynamics constant-input data cannot identify: coil lag tau in s "
        "(algebraic, default 0.015) or voltage filter eta in 1/s (bouc-wen, default 190)",
    )
    fitd.add_argument("--json", action="store_true", help="print the errors as one JSON line")
    fitd.add_argument(
        "--force", action="store_true", help="replace an --out file fit-damper did not write"
    )
    fitd.set_defaults(func=_cmd_fit_damper)

    rig = sub.add_parser(
        "rig", help="synthetic damper test-rig CSV from a device model (for fit-damper)"
    )
    device = rig.add_mutually_exclusive_group()
    device.add_argument("--model", choices=("algebraic", "bouc-wen"),
                        help="the project's device (default algebraic: MRDamperParams(); "
                        "bouc-wen: Spencer et al.'s published parameters)")  # fmt: skip
    device.add_argument("--device", metavar="DEVICE.toml", help="a device file instead of --model")
    rig.add_argument("--out", required=True, metavar="DATA.csv")
    rig.add_argument("--frequencies", type=_float_list, metavar="F1,F2", help="Hz (2,3.5,5)")
    rig.add_argument("--amplitudes", type=_float_list, metavar="A1,A2", help="m (0.005,0.01)")
    rig.add_argument("--levels", type=_float_list, metavar="L1,L2",
                     help="currents A (0,0.5,1,1.5,2) or voltages V (0,0.75,1.5,2.25), "
                     "from 0 to the device's limit (default: evenly to it)")  # fmt: skip
    rig.add_argument("--cycles", type=_positive_float, default=2.0, help="per record (2)")
    rig.add_argument("--rate", type=_positive_float, default=2000.0, help="samples/s (2000)")
    rig.add_argument("--noise", type=float, default=0.0,
                     help="force noise, fraction of each record's RMS force (0)")  # fmt: skip
    rig.add_argument("--displacement-noise", type=float, default=0.0, help="m (0)")
    rig.add_argument("--seed", type=int, default=0, help="noise seed (0)")
    rig.add_argument("--no-velocity", action="store_true", help="leave out the velocity column")
    rig.add_argument("--force", action="store_true", help="replace --out if it exists")
    rig.set_defaults(func=_cmd_rig)

    tune = sub.add_parser("tune", help="tune controllers on Optuna and Dask: fronts and picks")
    tune.add_argument("tune", metavar="TUNE.toml")
    tune.add_argument("--out", required=True, help="study folder (a rerun continues the study)")
    tune.add_argument(
        "--trials", type=_trial_count, help="trials per controller (default the file's)"
    )
    _add_cluster_options(tune)
    tune.add_argument("--force", action="store_true", help="delete the folder's study first")
    tune.add_argument("--tuning-md", metavar="PATH", help="splice tuning.md into this document")
    tune.add_argument("--league-md", metavar="PATH", help="also write the tuned league here")
    tune.add_argument("--quiet", action="store_true", help="no progress bar")
    tune.set_defaults(func=_cmd_tune)
    parser.sub_commands = sub.choices  # name -> its parser (errors in its name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``suspension`` console script; returns the exit status."""
    from sim.render.gl import select_backend

    as_program = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["view"]:
        os.environ["MUJOCO_GL"] = "glfw"  # the interactive viewer needs a window, not EGL
    select_backend()  # MUJOCO_GL (default egl) before anything imports mujoco
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # argparse reports these against the top-level parser: name the sub-command
        parser.sub_commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    code = _run(args)
    if as_program:
        # The process exits next: out of the collector's reach, the objects of the
        # imports cost no collection at interpreter shut-down (~0.2 s with SciPy and
        # matplotlib loaded); memory goes back to the system either way.
        gc.freeze()
    return code


def _os_problem(exc: OSError) -> str:
    """One line for an ``OSError``: its path(s) and the system's words, or its message."""
    if exc.filename is None or exc.strerror is None:
        return " ".join(str(exc).split()) or type(exc).__name__
    paths = repr(str(exc.filename))
    if exc.filename2 is not None:
        paths += f" -> {str(exc.filename2)!r}"
    return f"{paths}: {exc.strerror}"


def _run(args: argparse.Namespace) -> int:
    """The sub-command's exit status; user errors and failures as one line."""
    try:
        return int(args.func(args))
    except (SimulationDiverged, WorkerLost) as exc:  # a run blew up; a worker died
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except UserError as exc:  # bad input: one line, exit 2
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # the file system or the network refused (read-only, full, gone)
        print(f"suspension: error: {_os_problem(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("suspension: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
