"""Atomic file output: a file is either absent, the old version, or complete.

Everything the command line writes goes through these helpers: write to a
temporary file in the same folder (``.<name>.<pid>.<random>.tmp``), flush and
fsync it, rename it over the target, then fsync the folder so the rename
itself survives a power cut. A temporary file is removed when its write
fails or is interrupted (Ctrl-C, or SIGTERM once :func:`terminate_as_exit`
is installed); one left by a process that no longer exists (a ``kill -9``)
is removed by the next write of the same file.

A command that writes several files that belong together (``simulate``'s
trajectory, metrics and figure) writes them inside :func:`output_set`: each
file is written to its temporary name as usual, and the renames wait until
the set is complete, so a failure or an interrupt before that leaves every
old file in place, never a mix of new and old.

JSON is strict (RFC 8259): a NaN or an infinity is written as ``null``.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import math
import os
import re
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from models.errors import UserError
from models.schema import given_path

EXIT_TERMINATED = 143
"""Exit status after SIGTERM (128 + 15), as a shell reports it."""


def _file_mode() -> int:
    """Permissions of a new file under the process umask (mkstemp's are 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


FILE_MODE = _file_mode()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def temporary_prefix(path: Path) -> str:
    """The prefix of this process's temporary files for ``path``."""
    return f".{path.name}.{os.getpid()}."


@contextlib.contextmanager
def naming_target(path: str | Path) -> Iterator[None]:
    """Re-raise an ``OSError`` about ``path``'s temporary file as one about ``path``.

    The temporary's name (``.<name>.<pid>.<random>.tmp``) means nothing to
    whoever asked for ``path``: a folder where no file can be made (``/proc``),
    a full disk or a failed rename are reported with the path they gave.
    """
    path = Path(path)
    try:
        yield
    except OSError as exc:
        if exc.filename is None or not Path(exc.filename).name.startswith(temporary_prefix(path)):
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporary files of ``path`` left by processes that no longer exist.

    Only names of this module's pattern (``.<name>.<pid>.<random>.tmp``, or
    ``.tmp.<ext>`` for a writer that needs the extension, the video's) with
    a dead ``pid`` are removed; a live process's files are its own.

    Returns:
        The files removed.
    """
    path = Path(path)
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.[^/]+\.tmp(\.[a-z0-9]+)?$")
    removed = []
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match and not _pid_alive(int(match.group(1))):
            with contextlib.suppress(OSError):
                entry.unlink()
                removed.append(entry)
    return removed


def fsync_file(path: str | Path) -> None:
    """fsync a closed file (one another program wrote, e.g. the video encoder)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_directory(folder: str | Path) -> None:
    """fsync a folder, so that a rename inside it is durable."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


_STAGED: contextvars.ContextVar[list[tuple[Path, Path]] | None] = contextvars.ContextVar(
    "_STAGED", default=None
)


@contextlib.contextmanager
def output_set() -> Iterator[None]:
    """Write the files of one result together: every :func:`write_atomic` inside keeps
    its complete temporary file, and they are renamed over their targets when the
    block ends without an error.

    On an error or an interrupt inside the block the temporary files are
    removed and every old file stays. If a rename fails (a target that cannot
    be replaced), the files already renamed are put back from hard links made
    beforehand, and those that did not exist before are removed, so the set is
    still the old one (where the file system has no hard links, the files
    renamed before the failure over old ones stay new).
    """
    with staged_writes() as staged:
        yield
    _commit(staged)


@contextlib.contextmanager
def staged_writes() -> Iterator[list[tuple[Path, Path]]]:
    """The writes inside, staged and not renamed: yields the ``(temporary, target)``
    pairs, for another process's :func:`output_set` to take over (:func:`adopt`).
    An error or an interrupt inside removes the temporary files."""
    staged: list[tuple[Path, Path]] = []
    token = _STAGED.set(staged)
    try:
        yield staged
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        _STAGED.reset(token)


def adopt(pairs: Iterable[tuple[str | Path, str | Path]]) -> None:
    """Make staged writes of another process (:func:`staged_writes`) part of the
    :func:`output_set` running here: renamed with it, or removed with it.

    Raises:
        RuntimeError: no output set is open in this context (a bug).
    """
    staged = _STAGED.get()
    if staged is None:
        raise RuntimeError("adopt() needs an open output_set()")
    staged.extend((Path(tmp), Path(path)) for tmp, path in pairs)


def _commit(staged: list[tuple[Path, Path]]) -> None:
    """Rename every staged temporary file over its target, or none (see :func:`output_set`)."""
    backups: dict[Path, Path] = {}
    new: set[Path] = set()  # targets that did not exist: a roll-back removes them
    done: list[Path] = []
    try:
        for tmp, path in staged:
            if not path.exists():
                new.add(path)
            elif path not in backups:
                backup = tmp.with_name(tmp.name + ".old")
                with contextlib.suppress(OSError):
                    os.link(path, backup)
                    backups[path] = backup
        for tmp, path in staged:
            with naming_target(path):
                os.replace(tmp, path)
            done.append(path)
    except BaseException:
        for path in done:
            with contextlib.suppress(OSError):
                if path in backups:
                    os.replace(backups.pop(path), path)
                elif path in new:
                    path.unlink()
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        for backup in backups.values():
            backup.unlink(missing_ok=True)
    for folder in {path.parent for _, path in staged}:
        fsync_directory(folder)


def write_atomic(path: str | Path, write: Callable[[Any], None], *, binary: bool = False) -> Path:
    """Create ``path`` atomically; ``write(handle)`` fills the temporary file (inside
    :func:`output_set`, the rename waits for the set).

    Returns:
        The path written (or to be written, inside a set).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    with naming_target(path):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temporary_prefix(path), suffix=".tmp")
        try:
            with os.fdopen(
                fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8"})
            ) as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, FILE_MODE)
            staged = _STAGED.get()
            if staged is not None:
                staged.append((Path(tmp), path))
                return path
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    fsync_directory(path.parent)
    return path


def json_ready(data: Any) -> Any:
    """``data`` with every non-finite float replaced by ``None`` (recursively)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: json_ready(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_ready(v) for v in data]
    if hasattr(data, "item") and getattr(data, "ndim", None) == 0:  # a NumPy scalar
        return json_ready(data.item())
    return data


def json_text(data: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``data`` (NaN and infinities as ``null``), with a newline."""
    return json.dumps(json_ready(data), indent=indent, allow_nan=False) + "\n"


def write_text(path: str | Path, text: str) -> Path:
    """Write a text file atomically."""
    return write_atomic(path, lambda f: f.write(text))


def write_json(path: str | Path, data: Any) -> Path:
    """Write strict JSON (indented, trailing newline, NaN as ``null``) atomically."""
    return write_text(path, json_text(data))


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (format from the suffix)."""
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
        # What ``tight_layout()`` leaves behind: the layout is done, yet savefig would
        # draw the whole figure once more first, unrendered (a fifth of a heatmap's
        # save). None: no engine (or the one ``figure.autolayout`` asks for).
        fig.set_layout_engine(None)
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    return write_atomic(path, lambda f: fig.savefig(f, format=fmt, **kwargs), binary=True)


@contextlib.contextmanager
def sigint_handler(handler: Callable[[int, Any], None]) -> Iterator[None]:
    """Route SIGINT to ``handler`` for the block, then restore the previous one.

    Only the main thread may install signal handlers; elsewhere this is a
    no-op and Ctrl-C keeps Python's default behaviour.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def terminate_as_exit() -> None:
    """Make SIGTERM raise ``SystemExit(143)`` in the main thread.

    Then every ``finally`` and ``except BaseException`` runs, so the
    temporary file being written is removed, as on Ctrl-C.
    """

    def handler(signum: int, frame: Any) -> None:
        del signum, frame
        raise SystemExit(EXIT_TERMINATED)

    signal.signal(signal.SIGTERM, handler)


def check_output_file(path: str | Path, *, what: str = "output file") -> Path:
    """Refuse an output file path before any work: empty, a folder, or under a file.

    Raises:
        UserError: one line naming the path and the problem.
    """
    text = str(path)
    path = given_path(path, what=what)
    if path.is_dir():
        raise UserError(f"{what} {text!r} is a folder")
    _check_parents(path, what=what)
    return path


def check_output_folder(
    path: str | Path, *, what: str = "output folder", files: Iterable[str] = ()
) -> Path:
    """Refuse an output folder before any work: empty, a file, under a file, or
    one of the ``files`` it will hold already a folder.

    Raises:
        UserError: one line naming the path and the problem.
    """
    text = str(path)
    path = given_path(path, what=what, example="--out renders/run")
    if path.exists() and not path.is_dir():
        raise UserError(f"{what} {text!r} exists and is not a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):  # read-only too (EROFS)
            raise UserError(f"{what} {text!r}: cannot write in it")
    else:
        _check_parents(path, what=what)
    for name in files:
        if (path / name).is_dir():
            raise UserError(f"{what} {text!r}: {name!r} in it is a folder, not a file")
    return path


def _check_parents(path: Path, *, what: str) -> None:
    """The nearest existing folder above ``path`` must be a folder this process can
    write in (also where ``path`` exists: an atomic write renames a new file over it)."""
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise UserError(f"{what} {str(path)!r}: {str(parent)!r} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):  # read-only too (EROFS)
                raise UserError(f"{what} {str(path)!r}: cannot write in {str(parent)!r}")
            return
