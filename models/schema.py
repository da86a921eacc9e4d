"""The base of every user-written file's schema (pydantic v2), and its one-line messages.

Every file a user writes (vehicle, MR device, scenario, sweep, tune) is a
pydantic model deriving from :class:`Schema`: unknown keys are refused
(``extra="forbid"``), numbers must be finite, and a validation failure
becomes one :class:`~models.errors.UserError` line naming the file, the key
path and the problem (:func:`validate`).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from models.errors import UserError

S = TypeVar("S", bound=pydantic.BaseModel)


class Schema(pydantic.BaseModel):
    """Frozen, strict about unknown keys, finite numbers only."""

    model_config = pydantic.ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True
    )


def key_path(loc: tuple[int | str, ...]) -> str:
    """``("road", "amplitude")`` as ``[road] amplitude``; ``("duration",)`` as ``duration``."""
    parts = [str(p) for p in loc if not (isinstance(p, str) and p.startswith("function-"))]
    if not parts:
        return "(top level)"
    if len(parts) == 1:
        return parts[0]
    return f"[{'.'.join(parts[:-1])}] {parts[-1]}"


def one_line(exc: pydantic.ValidationError, *, source: str) -> str:
    """The first error of a pydantic ``ValidationError`` as one line.

    Args:
        exc: the validation error.
        source: what was validated, e.g. ``"scenario file 'x.toml'"``.

    Returns:
        ``"{source}: {key path}: {problem}, got {value}"``; the count of
        further errors is appended when there are more.
    """
    errors = exc.errors(include_url=False)
    first = errors[0]
    where = key_path(tuple(first["loc"]))
    kind = first["type"]
    msg = str(first["msg"])
    if kind == "extra_forbidden":
        problem = "unknown key"
    elif kind == "missing":
        problem = "missing (required)"
    else:
        problem = msg[0].lower() + msg[1:] if msg else kind
        problem = problem.removeprefix("value error, ")
        if "input" in first and kind not in ("union_tag_invalid",):
            problem += f", got {first['input']!r}"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{source}: {where}: {problem}{more}"


def validate(model: type[S], data: Mapping[str, Any], *, source: str) -> S:
    """Validate ``data`` into ``model``; a failure is one :class:`UserError` line.

    Args:
        model: the schema class.
        data: the mapping (from TOML or Python keyword arguments).
        source: what it is, for the message (``"scenario file 'x.toml'"``,
            ``"scenario"``).

    Raises:
        UserError: the first problem, with its key path.
    """
    try:
        return model.model_validate(dict(data))
    except pydantic.ValidationError as exc:
        raise UserError(one_line(exc, source=source)) from None


def read_toml(path: str | Path, *, kind: str) -> dict[str, Any]:
    """Parse a TOML file, every failure as one :class:`UserError` naming the file.

    Args:
        path: the file.
        kind: what it is, for the message (``"vehicle"``, ``"scenario"``, ...).

    Raises:
        UserError: missing, unreadable or invalid TOML.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{kind} file {str(path)!r} not found") from None
    except IsADirectoryError:
        raise UserError(f"{kind} file {str(path)!r} is a directory") from None
    except OSError as exc:
        raise UserError(f"{kind} file {str(path)!r} cannot be read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{kind} file {str(path)!r} is not valid TOML: {exc}") from None
