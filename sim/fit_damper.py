"""``suspension fit-damper``: read test-rig CSV, fit a device model, write DEVICE.toml and plots.

CSV format (header row, comma-separated, SI units, the project's signs)::

    time          s, strictly increasing within a record
    displacement  m, the extension (positive: the damper longer)
    force         N, positive when it pushes the ends apart
    current | voltage   A | V, constant within a record (exactly one of the two)
    velocity      m/s, optional (else differentiated: models.damper_fit.differentiate)
    record        optional integer test label (else a new record starts
                  wherever the level changes by more than 5 % of its largest value)

Everything is checked before anything is written; every problem is one
:class:`~models.errors.UserError` line naming the file, the column and the row.
"""

from __future__ import annotations

import csv
import difflib
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from models.damper_fit import (
    MAX_DISPLACEMENT,
    MAX_FORCE,
    MAX_LEVEL,
    MAX_VELOCITY,
    MIN_PEAK_FORCE,
    MODELS,
    FitResult,
    Record,
    check_records,
    differentiate,
    fit,
    predict,
    rms_error,
)
from models.device import device_toml
from models.errors import UserError
from models.mr_damper import MRDamperParams, SpencerParams
from models.schema import field_ranges

REQUIRED = ("time", "displacement", "force")
LEVELS = ("current", "voltage")
OPTIONAL = ("velocity", "record")
KNOWN = (*REQUIRED, *LEVELS, *OPTIONAL)
LEVEL_TOLERANCE = 0.05
"""A record's level may vary by this fraction of the file's largest |level| (sensor noise)."""


def read_records(path: str | Path) -> tuple[list[Record], str]:
    """Records from a rig CSV.

    Args:
        path: the CSV file.

    Returns:
        ``(records, level_name)``, ``level_name`` ``"current"`` or ``"voltage"``.

    Raises:
        UserError: unreadable file; missing, unknown (misspelled) or repeated
            columns; a value that is not a finite number; a value outside what a
            damper rig measures (a negative level or one above
            :data:`~models.damper_fit.MAX_LEVEL`, a displacement, velocity or
            force beyond its ``MAX_*`` bound, a largest force below
            :data:`~models.damper_fit.MIN_PEAK_FORCE`); time not increasing;
            a level varying within a record.
    """
    path = Path(path)
    source = f"data file {str(path)!r}"
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # Excel writes a BOM
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise UserError(f"{source} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{source} cannot be read: {exc}") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise UserError(f"{source} is empty (expected a header row: {', '.join(KNOWN)})")
    header = [h.strip().lower() for h in rows[0]]
    for name in header:
        if name not in KNOWN:
            near = difflib.get_close_matches(name, KNOWN, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise UserError(
                f"{source}: unknown column {name!r}{hint}; columns are {', '.join(KNOWN)}"
            )
    if len(set(header)) != len(header):
        raise UserError(f"{source}: a column is repeated in the header {header}")
    for name in REQUIRED:
        if name not in header:
            raise UserError(
                f"{source}: column {name!r} is missing (required: {', '.join(REQUIRED)})"
            )
    given = [name for name in LEVELS if name in header]
    if len(given) != 1:
        raise UserError(
            f"{source}: needs exactly one of the columns 'current' (A) or 'voltage' (V), "
            f"got {given or 'neither'}"
        )
    level_name = given[0]
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise UserError(
                f"{source}: row {i + 2} has {len(row)} values, the header {len(header)}"
            )
        for j, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                value = math.nan if not cell.strip() else None
                if value is None:
                    raise UserError(
                        f"{source}: row {i + 2}, column {header[j]!r}: not a number, got {cell!r}"
                    ) from None
            if not math.isfinite(value):
                raise UserError(
                    f"{source}: row {i + 2}, column {header[j]!r}: not a finite number "
                    f"(NaN, inf or empty), got {cell.strip()!r}"
                )
            data[i, j] = value
    if len(data) == 0:
        raise UserError(f"{source}: no data rows")
    col = {name: data[:, header.index(name)] for name in header}
    _check_ranges(col, level_name=level_name, source=source)
    level = col[level_name]
    if "record" in col:
        bounds = np.nonzero(np.diff(col["record"]) != 0)[0] + 1
    else:
        span = max(float(np.max(np.abs(level))), 1e-12)
        bounds = np.nonzero(np.abs(np.diff(level)) > LEVEL_TOLERANCE * span)[0] + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(data)]])
    span = max(float(np.max(np.abs(level))), 1e-12)
    records = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        t = col["time"][a:b]
        step = np.diff(t)
        if np.any(step <= 0.0):
            k = a + int(np.argmax(step <= 0.0)) + 1
            raise UserError(
                f"{source}: row {k + 2}: time is not increasing "
                f"({col['time'][k - 1]:g} s, then {col['time'][k]:g} s)"
            )
        lv = level[a:b]
        if np.ptp(lv) > LEVEL_TOLERANCE * span:
            raise UserError(
                f"{source}: rows {a + 2}-{b + 1}: the {level_name} varies within one record "
                f"({lv.min():g} to {lv.max():g}); every record must hold one level"
            )
        x = col["displacement"][a:b]
        if "velocity" in col:
            v = col["velocity"][a:b]
        elif len(t) >= 3:
            v = differentiate(t, x)
            if np.max(np.abs(v)) > MAX_VELOCITY:
                raise UserError(
                    f"{source}: rows {a + 2}-{b + 1}: the velocity differentiated from column "
                    f"'displacement' reaches {np.max(np.abs(v)):.3g} m/s, faster than the "
                    f"{MAX_VELOCITY:g} m/s of any damper rig (the displacement is in m: mm? "
                    "divide by 1000; time in s)"
                )
        else:
            raise UserError(
                f"{source}: rows {a + 2}-{b + 1}: a record of {len(t)} samples; at least 3 are "
                "needed to differentiate the displacement (or give a 'velocity' column)"
            )
        records.append(Record(t=t, x=x, v=v, force=col["force"][a:b], level=float(np.median(lv))))
    return records, level_name


def _check_ranges(col: dict[str, np.ndarray], *, level_name: str, source: str) -> None:
    """Refuse a column outside what a damper rig measures: a unit slip (mm, mA, kN)
    that the fit would turn into a device a thousand times off, or into a message
    about a fitted parameter. Bounds: :mod:`models.damper_fit` (``MAX_*``).

    Raises:
        UserError: the first offending row and column, with the unit expected.
    """
    unit = {"current": "A", "voltage": "V"}[level_name]
    small = {"current": "mA", "voltage": "mV"}[level_name]
    checks = [
        (level_name, col[level_name] < 0.0,
         f"{unit} is negative: give its size, 0 or more (an MR damper's field and force "
         "do not depend on the sign)"),
        (level_name, col[level_name] > MAX_LEVEL,
         f"{unit} is above {MAX_LEVEL:g} {unit}, more than any MR damper takes (the column "
         f"is in {unit}: {small}? divide by 1000)"),
        ("displacement", np.abs(col["displacement"]) > MAX_DISPLACEMENT,
         f"m is beyond +-{MAX_DISPLACEMENT:g} m, more than a car damper's whole stroke (the "
         "column is in m: mm? divide by 1000)"),
        ("velocity", np.abs(col["velocity"]) > MAX_VELOCITY if "velocity" in col else None,
         f"m/s is beyond +-{MAX_VELOCITY:g} m/s, faster than any damper rig (the column is "
         "in m/s: mm/s? divide by 1000)"),
        ("force", np.abs(col["force"]) > MAX_FORCE,
         f"N is beyond +-{MAX_FORCE:g} N, more than any vehicle damper gives (the column is "
         "in N: mN? divide by 1000)"),
    ]  # fmt: skip
    for name, bad, why in checks:
        if bad is not None and np.any(bad):
            i = int(np.argmax(bad))
            raise UserError(f"{source}: row {i + 2}, column {name!r}: {col[name][i]:g} {why}")
    peak = float(np.max(np.abs(col["force"])))
    if peak < MIN_PEAK_FORCE:
        raise UserError(
            f"{source}: column 'force': the largest |force| is {peak:g} N, below the "
            f"{MIN_PEAK_FORCE:g} N that even small MR dampers exceed (the column is in N: kN? "
            "multiply by 1000)"
        )


def loops_figure(params, records: Sequence[Record], path: Path, *, title: str) -> Path:
    """Measured against fitted force-velocity and force-displacement loops, one column per level.

    Args:
        params: the fitted device parameters.
        records: the records.
        path: the PNG.
        title: figure title.

    Returns:
        The path written.
    """
    from matplotlib.figure import Figure

    from sim.outputs import save_figure

    fitted = predict(params, records)
    levels = sorted({r.level for r in records})
    fig = Figure(figsize=(3.2 * len(levels), 6.0))
    axes = fig.subplots(2, len(levels), squeeze=False)
    for j, level in enumerate(levels):
        top, bottom = axes[0, j], axes[1, j]
        for r, f in zip(records, fitted, strict=True):
            if r.level != level:
                continue
            top.plot(r.v, r.force, ".", ms=1.0, color="0.6")
            top.plot(r.v, f, "-", lw=0.8)
            bottom.plot(1e3 * r.x, r.force, ".", ms=1.0, color="0.6")
            bottom.plot(1e3 * r.x, f, "-", lw=0.8)
        top.set_title(f"level {level:g}")
        top.set_xlabel("velocity [m/s]")
        bottom.set_xlabel("displacement [mm]")
    axes[0, 0].set_ylabel("force [N] (grey: measured, lines: fitted)")
    axes[1, 0].set_ylabel("force [N]")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def check_device_target(out: str | Path) -> Path:
    """The device file a fit writes, refused where it cannot be one: a name not ending
    in ``.toml``, or a directory (the command line checks this before whether the
    file exists, so a CSV given as ``--out`` is refused for its name, not offered
    ``--force``).

    Raises:
        UserError: one line naming ``out``.
    """
    out = Path(out)
    if out.suffix != ".toml":
        raise UserError(f"--out {str(out)!r}: the device file must end in .toml")
    if out.is_dir():
        raise UserError(f"--out {str(out)!r} is a directory")
    return out


def fit_damper(
    data: str | Path,
    *,
    model: str,
    out: str | Path,
    validate: str | Path | None = None,
    lag: float | None = None,
) -> dict[str, Any]:
    """Read, check, fit, write ``out`` and its plots; the errors as a dict.

    Nothing is written until both data files have been read and checked and
    the fit has run.

    Args:
        data: the fitting CSV.
        model: ``"algebraic"`` or ``"bouc-wen"``.
        out: the device file (``.toml``); plots ``<stem>_fit.png`` and
            ``<stem>_validate.png`` beside it.
        validate: another CSV to measure the fitted model on.
        lag: the user-set dynamics the data cannot identify: the coil lag
            ``tau`` (s) of the algebraic model, or the Bouc-Wen voltage filter
            rate ``eta`` (1/s); default 0.015 s / 190 1/s.

    Returns:
        ``{"model", "fit_rms_n", "fit_rms_rel", "validate_rms_n", "validate_rms_rel",
        "fit_seconds", "fit_cpu_seconds", "samples", "records", "out", "plots"}`` (validate values
        ``None`` without ``validate``).

    Raises:
        UserError: bad data or options (one line).
    """
    if model not in MODELS:
        raise UserError(f"unknown damper model {model!r} (valid: {', '.join(MODELS)})")
    out = check_device_target(out)
    if lag is not None:
        # The range is the device file's (the schema's), so --lag and the file agree.
        schema, name, what = {
            "algebraic": (MRDamperParams, "tau", "the coil lag"),
            "bouc-wen": (SpencerParams, "eta", "the voltage filter rate"),
        }[model]
        try:
            schema(**{name: lag})
        except UserError:
            raise UserError(
                f"--lag for model {model} is {what} {name}, a finite number in "
                f"{field_ranges(schema)[name]}, got {lag:g}"
            ) from None
    records, level_name = read_records(data)
    if model == "algebraic" and level_name != "current":
        raise UserError(
            f"data file {str(data)!r}: the algebraic model is driven by a coil current; the data "
            "gives 'voltage' (fit --model bouc-wen, or give a 'current' column)"
        )
    check_records(records, model=model, source=f"data file {str(data)!r}")
    checked = None
    if validate is not None:
        checked, validate_level = read_records(validate)
        if validate_level != level_name:
            raise UserError(
                f"data file {str(validate)!r} gives {validate_level}, the fitting data {level_name}"
            )
    options: dict[str, float] = {"source": f"data file {str(data)!r}"}
    if lag is not None:
        options["tau" if model == "algebraic" else "eta"] = lag
    result: FitResult = fit(records, model=model, **options)
    val = rms_error(predict(result.params, checked), checked) if checked else (None, None)
    summary = {
        "model": model,
        "fit_rms_n": result.rms_n,
        "fit_rms_rel": result.rms_rel,
        "validate_rms_n": val[0],
        "validate_rms_rel": val[1],
        "fit_seconds": result.seconds,
        "fit_cpu_seconds": result.cpu_seconds,
        "samples": result.samples,
        "records": result.records,
    }
    # No times in the file: a refit of the same data writes the same bytes (and the
    # same sha256, which a scenario run records); they are in the summary.
    fit_info: dict[str, Any] = {
        "data": _beside(data, out),
        "rms_n": result.rms_n,
        "rms_rel": result.rms_rel,
        "samples": result.samples,
        "records": result.records,
        "levels": list(result.levels),
    }
    if checked:
        fit_info.update(
            validate_data=_beside(validate, out), validate_rms_n=val[0], validate_rms_rel=val[1]
        )
    from sim.outputs import write_text

    write_text(out, device_toml(result.params, input_name=level_name, fit=fit_info))
    plots = [
        loops_figure(result.params, records, out.with_name(f"{out.stem}_fit.png"),
                     title=f"{model} fit to {Path(data).name}: RMS error "
                     f"{100 * result.rms_rel:.2f} % of the RMS force"),
    ]  # fmt: skip
    if checked:
        plots.append(
            loops_figure(result.params, checked, out.with_name(f"{out.stem}_validate.png"),
                         title=f"{model} fit on {Path(validate).name}: RMS error "
                         f"{100 * val[1]:.2f} % of the RMS force")
        )  # fmt: skip
    summary.update(out=str(out), plots=[str(p) for p in plots])
    return summary


def _beside(data: str | Path, out: Path) -> str:
    """``data``'s path as seen from the folder of the device file ``out`` (POSIX)."""
    return Path(os.path.relpath(Path(data).absolute(), out.absolute().parent)).as_posix()


__all__ = ["KNOWN", "check_device_target", "fit_damper", "loops_figure", "read_records"]
