"""The base of every user-written file's schema (pydantic v2), and its one-line messages.

Every file a user writes (vehicle, MR device, scenario, sweep, tune) is a
pydantic model deriving from :class:`Schema`: unknown keys are refused
(``extra="forbid"``), numbers must be finite, and a validation failure
becomes one :class:`~models.errors.UserError` line naming the file, the key
path and the problem (:func:`validate`).
"""

from __future__ import annotations

import contextvars
import difflib
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import annotated_types
import pydantic
import pydantic_core

from models.errors import UserError

S = TypeVar("S", bound=pydantic.BaseModel)

# True while a schema validates: a nested schema's __init__ then leaves its
# errors to the outer one, which knows the whole key path.
_VALIDATING: contextvars.ContextVar[bool] = contextvars.ContextVar("_VALIDATING", default=False)


class Schema(pydantic.BaseModel):
    """Frozen, strict about unknown keys, finite numbers only.

    Constructing one directly (``VehicleParams(m_body=-1.0)``) fails with the
    same one-line :class:`UserError` as a file would, naming the schema by
    :attr:`schema_name`; nested inside another schema, its errors carry the
    outer key path instead.
    """

    model_config = pydantic.ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True
    )
    schema_name: ClassVar[str] = ""
    """How a message names this schema (``"vehicle"``); default the class name."""

    def __init__(self, /, **data: Any) -> None:
        token = _VALIDATING.set(True) if not _VALIDATING.get() else None
        try:
            super().__init__(**data)
        except pydantic.ValidationError as exc:
            if token is None:  # nested: the outer schema reports it with the full key path
                raise
            raise UserError(one_line(exc, source=self.schema_name or type(self).__name__)) from None
        finally:
            if token is not None:
                _VALIDATING.reset(token)


class StrictSchema(Schema):
    """A :class:`Schema` that coerces nothing: ``"1.0"`` is not a number, ``2.0`` not
    an integer, ``true`` not 1 (an integer is a float); the sweep and tune files'
    schemas, whose fields are plain annotations rather than :func:`number`'s."""

    model_config = pydantic.ConfigDict(strict=True)  # merged with Schema's


def number(
    default: float,
    *,
    unit: str,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> Any:
    """A finite number field with a physical range: one line per field.

    Integers are accepted (as floats); booleans and strings are refused
    (``c_sky = "big"`` is a wrong type, never parsed).

    Args:
        default: the default value.
        unit: SI unit, shown by :func:`field_ranges` (``"kg"``, ``"N/m"``, ``"-"``).
        ge, gt, le, lt: the bounds (inclusive ``ge``/``le``, exclusive ``gt``/``lt``).
    """
    return pydantic.Field(
        default, strict=True, ge=ge, gt=gt, le=le, lt=lt, json_schema_extra={"unit": unit}
    )


def field_ranges(model: type[pydantic.BaseModel]) -> dict[str, str]:
    """Each numeric field's documented range, e.g. ``{"m_body": "[10, 1e+05] kg"}``.

    Read from the fields' constraints, so the documentation cannot drift
    from the validation.
    """
    out: dict[str, str] = {}
    for name, info in model.model_fields.items():
        low, high, lo_open, hi_open = "-inf", "inf", True, True
        for c in info.metadata:
            if isinstance(c, annotated_types.Ge):
                low, lo_open = f"{c.ge:g}", False
            elif isinstance(c, annotated_types.Gt):
                low, lo_open = f"{c.gt:g}", True
            elif isinstance(c, annotated_types.Le):
                high, hi_open = f"{c.le:g}", False
            elif isinstance(c, annotated_types.Lt):
                high, hi_open = f"{c.lt:g}", True
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        if "unit" not in extra:
            continue
        out[name] = (
            f"{'(' if lo_open else '['}{low}, {high}{')' if hi_open else ']'} {extra['unit']}"
        )
    return out


# The names pydantic puts in an error's location for the branch of a union
# (``MRDamperParams | str``): a model's class name or a scalar type.
_SCALAR_BRANCHES = frozenset({"str", "int", "float", "bool"})


def _union_branch(part: int | str) -> bool:
    if not isinstance(part, str):
        return False
    if part in _SCALAR_BRANCHES or part.startswith("function-"):
        return True
    # A class name: keys are snake_case (Spencer's single-letter "A" stays a key).
    return part[:1].isupper() and any(c.islower() for c in part)


NESTED = "nested_file"
"""The error type of :func:`nested_error`: its message already says what was given."""


def nested_error(exc: UserError) -> pydantic_core.PydanticCustomError:
    """A field's error that is another file's one-line message (a device file a
    scenario names), raised from the field's validator: reported as it stands,
    without the field's own value appended (the path, which the message names)."""
    return pydantic_core.PydanticCustomError(NESTED, "{message}", {"message": str(exc)})


def key_path(loc: tuple[int | str, ...]) -> str:
    """``("road", "amplitude")`` as ``[road] amplitude``; ``("duration",)`` as ``duration``
    (union branch names such as ``MRDamperParams`` left out)."""
    parts = [str(p) for p in loc if not _union_branch(p)]
    if not parts:
        return "(top level)"
    if len(parts) == 1:
        return parts[0]
    return f"[{'.'.join(parts[:-1])}] {parts[-1]}"


def one_line(exc: pydantic.ValidationError, *, source: str, prefix: tuple[str, ...] = ()) -> str:
    """The first error of a pydantic ``ValidationError`` as one line.

    Args:
        exc: the validation error.
        source: what was validated, e.g. ``"scenario file 'x.toml'"``.
        prefix: key path of the validated table inside the file (``("controller",)``).

    Returns:
        ``"{source}: {key path}: {problem}, got {value}"``; the count of
        further errors is appended when there are more.
    """
    errors = exc.errors(include_url=False)
    # A value that fails every branch of a union: report the branch of its own
    # kind (a table's errors, not "input should be a string").
    tabular = [e for e in errors if not any(p in _SCALAR_BRANCHES for p in e["loc"])]
    errors = tabular or errors
    # A misspelt required key is both a missing key and an unknown one: name the
    # unknown one (what the user typed), with the missing key it resembles.
    unknown = [e for e in errors if e["type"] == "extra_forbidden"]
    missing = [e for e in errors if e["type"] == "missing"]
    suggestion = ""
    if unknown and missing:
        errors = unknown + [e for e in errors if e["type"] != "extra_forbidden"]
        typed, parent = str(unknown[0]["loc"][-1]), unknown[0]["loc"][:-1]
        names = [str(e["loc"][-1]) for e in missing if e["loc"][:-1] == parent]
        close = difflib.get_close_matches(typed, names, n=1, cutoff=0.7)
        suggestion = f" (did you mean {close[0]!r}?)" if close else ""
    first = errors[0]
    loc = (*prefix, *first["loc"])
    where = key_path(loc)
    kind = first["type"]
    msg = str(first["msg"])
    if kind == "extra_forbidden" and isinstance(first.get("input"), Mapping):
        parts = [str(p) for p in loc]
        where, problem = f"[{'.'.join(parts)}]", "unknown table"
    elif kind == "extra_forbidden":
        problem = "unknown key" + suggestion
    elif kind == "missing":
        problem = "missing (required)"
    else:
        problem = msg[0].lower() + msg[1:] if msg else kind
        problem = problem.removeprefix("value error, ")
        if (
            "input" in first
            and kind not in ("union_tag_invalid", NESTED)
            and not isinstance(first["input"], Mapping)
        ):
            problem += f", got {first['input']!r}"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    if not loc:  # a check of the whole schema (a model validator): the source names it
        return f"{source}: {problem}{more}"
    return f"{source}: {where}: {problem}{more}"


def validate(
    model: type[S], data: Mapping[str, Any], *, source: str, prefix: tuple[str, ...] = ()
) -> S:
    """Validate ``data`` into ``model``; a failure is one :class:`UserError` line.

    Args:
        model: the schema class.
        data: the mapping (from TOML or Python keyword arguments).
        source: what it is, for the message (``"scenario file 'x.toml'"``,
            ``"scenario"``).
        prefix: key path of ``data`` inside the file, for the message.

    Raises:
        UserError: the first problem, with its key path.
    """
    if not isinstance(data, Mapping):
        where = f"[{'.'.join(prefix)}]" if prefix else "(top level)"
        raise UserError(f"{source}: {where}: must be a table, got {data!r}")
    token = _VALIDATING.set(True)
    try:
        return model.model_validate(dict(data))
    except pydantic.ValidationError as exc:
        raise UserError(one_line(exc, source=source, prefix=prefix)) from None
    finally:
        _VALIDATING.reset(token)


def given_path(path: str | Path, *, what: str, example: str = "") -> Path:
    """``path`` as a ``Path``, refusing an empty one (``Path("")`` is ``"."``, the
    current folder, which every later check would misname).

    Args:
        path: what the user gave.
        what: how the message names it (``"vehicle file"``).
        example: a path to suggest (``"--out renders/run"``).

    Raises:
        UserError: ``"the <what> path is empty"``.
    """
    if not str(path).strip():
        hint = f" (give one, e.g. {example})" if example else ""
        raise UserError(f"the {what} path is empty{hint}")
    return Path(path)


def read_toml(path: str | Path, *, kind: str) -> dict[str, Any]:
    """Parse a TOML file, every failure as one :class:`UserError` naming the file.

    Args:
        path: the file.
        kind: what it is, for the message (``"vehicle"``, ``"scenario"``, ...).

    Raises:
        UserError: missing, unreadable or invalid TOML.
    """
    path = given_path(path, what=f"{kind} file")
    try:
        # utf-8-sig: a byte-order mark (some Windows editors write one) is not TOML's
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise UserError(f"{kind} file {str(path)!r} not found") from None
    except IsADirectoryError:
        raise UserError(f"{kind} file {str(path)!r} is a directory") from None
    except OSError as exc:
        raise UserError(f"{kind} file {str(path)!r} cannot be read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{kind} file {str(path)!r} is not valid TOML: {exc}") from None


def validate_with(adapter: pydantic.TypeAdapter[Any], data: Any) -> Any:
    """``adapter.validate_python(data)`` with nested schemas reporting to it.

    Raises:
        pydantic.ValidationError: for the caller to turn into one line.
    """
    token = _VALIDATING.set(True)
    try:
        return adapter.validate_python(data)
    finally:
        _VALIDATING.reset(token)
