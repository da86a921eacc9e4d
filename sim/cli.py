"""The ``suspension`` command line.

Every user error (bad file, unknown key, invalid value) becomes one line on
stderr naming the problem and exit status 2; a failure while running (a
diverging simulation, a missing render driver) exits 1. No traceback reaches
the user.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from models.linear import FullCarLinear
from models.params import VehicleParams

EXIT_USAGE = 2
EXIT_FAILURE = 1


class UserError(ValueError):
    """Bad input from the user: reported in one line, exit status 2."""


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``suspension`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"suspension: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("suspension: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
