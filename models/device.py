"""Device files: a fitted (or hand-written) MR damper as a TOML file, and loading it.

::

    model = "bouc-wen"  # or "algebraic"
    input = "voltage"  # or "current": what the level of the fit data was

    [params]  # MRDamperParams fields, or SpencerParams fields + u_max
    c0a = 2100.0
    ...
    eta = 190.0  # user-set (not identifiable from constant-input data)
    u_max = 2.25  # the input's limit

    [fit]  # metadata written by `suspension fit-damper` (optional)
    data = "rig.csv"
    rms_n = 16.4
    rms_rel = 0.0200
    ...

Every key goes through one pydantic schema (:mod:`models.schema`): unknown
keys are refused, numbers must be finite, dampings, stiffnesses and limits
non-negative or positive. The coil lag (``tau``, algebraic) and the voltage
filter (``eta``, Bouc-Wen) are parameters of the file that a fit to
constant-current (constant-voltage) records cannot identify: the fit writes
the default (15 ms; Spencer et al.'s 190 1/s) or the user's ``--lag``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import pydantic

from models.errors import UserError
from models.mr_damper import MAX_INPUT, MRDamperParams, SpencerParams
from models.schema import Schema, given_path, number, read_toml, validate

NonNeg = pydantic.NonNegativeFloat
Pos = pydantic.PositiveFloat


class BoucWenParamsSchema(SpencerParams):
    """:class:`~models.mr_damper.SpencerParams` (a missing field keeps the published
    value) and the input limit ``u_max``, V or A."""

    u_max: float = number(2.25, unit="V or A", gt=0.0, le=MAX_INPUT)


class FitSchema(Schema):
    """What ``fit-damper`` records about the fit (RMS errors in N and relative to the RMS
    force; the data files relative to the device file's folder). ``seconds`` and
    ``cpu_seconds``, the fit's time, are read from files written before they moved to
    the command's output (a refit of the same data now writes the same file)."""

    data: str
    rms_n: NonNeg
    rms_rel: NonNeg
    samples: int = pydantic.Field(ge=1)
    records: int = pydantic.Field(ge=1)
    levels: list[float]
    seconds: NonNeg | None = None
    cpu_seconds: NonNeg | None = None
    validate_data: str | None = None
    validate_rms_n: NonNeg | None = None
    validate_rms_rel: NonNeg | None = None


class AlgebraicDeviceSchema(Schema):
    """A device file of the algebraic model."""

    model: Literal["algebraic"]
    input: Literal["current"] = "current"
    params: MRDamperParams = MRDamperParams()
    fit: FitSchema | None = None


class BoucWenDeviceSchema(Schema):
    """A device file of Spencer's Bouc-Wen model."""

    model: Literal["bouc-wen"]
    input: Literal["current", "voltage"] = "voltage"
    params: BoucWenParamsSchema
    fit: FitSchema | None = None


SCHEMAS = {"algebraic": AlgebraicDeviceSchema, "bouc-wen": BoucWenDeviceSchema}


@dataclasses.dataclass(frozen=True)
class Device:
    """A loaded device.

    Attributes:
        model: ``"algebraic"`` or ``"bouc-wen"``.
        input: ``"current"`` (A) or ``"voltage"`` (V).
        params: :class:`MRDamperParams` or :class:`SpencerParams`.
        u_max: the input's limit (``i_max`` for the algebraic model), A or V.
        source: the file it came from (``""`` for a mapping).
        sha256: the file's SHA-256 (``""`` for a mapping).
        fit: the file's ``[fit]`` table, or ``None``.
    """

    model: str
    input: str
    params: MRDamperParams | SpencerParams
    u_max: float
    source: str = ""
    sha256: str = ""
    fit: dict[str, Any] | None = None

    def damper(self):
        """A fresh ``mr`` damper mode realising forces with this device (:mod:`models.damper`)."""
        from models.damper import MRDamperMode
        from models.mr_damper import MRDamper

        if self.model == "algebraic":
            return MRDamperMode(MRDamper(self.params))
        from models.bouc_wen_mode import BoucWenDamperMode

        return BoucWenDamperMode(self.params, u_max=self.u_max)

    def describe(self) -> dict[str, Any]:
        """What a run should record about the device: file, hash, model, parameters, fit errors."""
        return {
            "device": self.source,
            "device_sha256": self.sha256,
            "device_model": self.model,
            "device_input": self.input,
            "device_params": self.params.model_dump(),
            "device_u_max": self.u_max,
            "device_fit_rms_rel": None if self.fit is None else self.fit.get("rms_rel"),
        }


def device_from_mapping(
    data: Mapping[str, Any], *, source: str = "device", path: str = "", sha256: str = ""
) -> Device:
    """Validate a device mapping (from TOML or Python) into a :class:`Device`.

    Raises:
        UserError: unknown model, unknown key, missing or invalid value (one line).
    """
    model = data.get("model")
    if model is None:
        raise UserError(
            f"{source}: model: missing (required: one of {', '.join(map(repr, SCHEMAS))})"
        )
    if model not in SCHEMAS:
        raise UserError(
            f"{source}: model: must be one of {', '.join(map(repr, SCHEMAS))}, got {model!r}"
        )
    doc = validate(SCHEMAS[model], data, source=source)
    fit = None if doc.fit is None else doc.fit.model_dump()
    if model == "algebraic":
        return Device(model, doc.input, doc.params, doc.params.i_max, path, sha256, fit)
    values = doc.params.model_dump()
    u_max = values.pop("u_max")
    return Device(model, doc.input, SpencerParams(**values), u_max, path, sha256, fit)


def load_device(path: str | Path) -> Device:
    """Load and validate a device file.

    Args:
        path: the TOML file (as written by ``suspension fit-damper``).

    Returns:
        The :class:`Device`; ``device.params`` is the :class:`MRDamperParams` or
        :class:`SpencerParams`, ``device.damper()`` a damper mode for the loop.

    Raises:
        UserError: an empty path, a missing or invalid file, unknown keys, bad values
            (one line).
    """
    path = given_path(path, what="device file")
    try:
        stat = path.stat()
    except OSError:  # read_toml names the problem
        return _load_device(str(path), 0, -1)
    # A scenario names its device once but validates it on every construction and
    # records it on every run: read and hash each version of the file once.
    return _load_device(str(path), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=64)
def _load_device(path: str, mtime_ns: int, size: int) -> Device:
    """:func:`load_device` of one version (``mtime_ns``, ``size``) of a file; a failure
    raises and is not cached."""
    del mtime_ns, size  # the cache key only
    data = read_toml(path, kind="device")
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return device_from_mapping(data, source=f"device file {path!r}", path=path, sha256=digest)


def resolve_device(
    spec: str | Path | Mapping[str, Any] | None,
    *,
    base_dir: str | Path = ".",
    source: str = "[damper] device",
) -> Device | None:
    """The device a scenario, sweep or tune file names, whichever way it names it.

    This is the one call for the ``[damper]`` table: ``device = "DEVICE.toml"``
    (a path, relative to the naming file's folder) or an inline
    ``[damper.device]`` table with the device file's keys (``model``,
    ``input``, ``[params]``).

    Args:
        spec: the path, the inline mapping, or ``None`` (no device: the
            built-in ``MRDamperParams()``).
        base_dir: folder relative paths are taken from (the naming file's).
        source: where the mapping came from, for messages.

    Returns:
        The :class:`Device`, or ``None`` for ``spec=None``.

    Raises:
        UserError: a missing or invalid device (one line).
    """
    if spec is None:
        return None
    if isinstance(spec, Mapping):
        return device_from_mapping(spec, source=source)
    path = Path(spec)
    return load_device(path if path.is_absolute() else Path(base_dir) / path)


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write a non-finite number {value} to a device file")
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to a device file")


def device_toml(
    params: MRDamperParams | SpencerParams,
    *,
    input_name: str,
    u_max: float | None = None,
    fit: Mapping[str, Any] | None = None,
) -> str:
    """The text of a device file (validated by reading it back through the schema).

    Args:
        params: the device.
        input_name: ``"current"`` or ``"voltage"``.
        u_max: the Bouc-Wen input limit; default the largest fitted level, else
            Spencer et al.'s 2.25 V.
        fit: the ``[fit]`` table.

    Returns:
        TOML text.
    """
    import tomllib

    model = "algebraic" if isinstance(params, MRDamperParams) else "bouc-wen"
    values = params.model_dump()
    if model == "bouc-wen":
        levels = list((fit or {}).get("levels", []))
        values["u_max"] = u_max if u_max is not None else (max(levels) if levels else 2.25)
    lag = "tau" if model == "algebraic" else "eta"
    lines = [
        "# MR damper device file (docs/dampers.md).",
        f'# "{lag}" is user-set: it cannot be identified from constant-{input_name} records.',
        f"model = {_toml_value(model)}",
        f"input = {_toml_value(input_name)}",
        "",
        "[params]",
        *(f"{k} = {_toml_value(float(v))}" for k, v in values.items()),
    ]
    if fit:
        lines += ["", "[fit]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in fit.items() if v is not None]
    text = "\n".join(lines) + "\n"
    device_from_mapping(tomllib.loads(text), source="device file being written")
    return text


__all__ = ["Device", "device_from_mapping", "device_toml", "load_device", "resolve_device"]
