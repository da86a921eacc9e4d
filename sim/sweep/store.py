"""The result store of one output folder: row files, the parquet table, the folder's lock.

Output folder::

    DIR/cases/<case_id>.json   one row per completed case, written atomically
                               (strict JSON: a NaN is ``null``)
    DIR/results.parquet        every row of this sweep, rewritten atomically
    DIR/.sweep.lock            held (``flock``) by the sweep writing DIR; holds its PID
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from models.errors import UserError
from sim.outputs import check_output_folder, json_text, write_atomic, write_text
from sim.sweep.case import is_row

LOCK_NAME = ".sweep.lock"


class ResultStore:
    """Rows of one output folder: ``DIR/cases/<id>.json`` and ``DIR/results.parquet``.

    Each row file is written atomically as its case completes, so an
    interrupted sweep keeps every completed case; the parquet table is rebuilt
    from the rows in memory (atomically) whenever :meth:`write_table` runs.
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.case_dir = self.out_dir / "cases"
        self.table_path = self.out_dir / "results.parquet"

    def row_path(self, cid: str) -> Path:
        """The row file of case ``cid``."""
        return self.case_dir / f"{cid}.json"

    def check_paths(self, case_ids: Sequence[str]) -> None:
        """Refuse a file where ``cases/`` goes, or a folder where a row file goes, before
        any case runs (:func:`sim.outputs.check_output_folder`): found only when
        writing, the sweep would stop after computing the case.

        Raises:
            UserError: one line naming the path and the problem.
        """
        check_output_folder(
            self.case_dir, what="row folder", files=[f"{cid}.json" for cid in case_ids]
        )

    def load(self, case_ids: Sequence[str]) -> dict[str, dict[str, Any]]:
        """Rows already on disk for ``case_ids``.

        A row file that cannot be read, is not JSON, or parses but is not a
        row of its case (:func:`~sim.sweep.case.is_row`: ``[]``,
        ``{"status": "ok"}``) counts as absent, so the case is recomputed.
        """
        rows = {}
        for cid in case_ids:
            try:
                data = json.loads(self.row_path(cid).read_text("utf-8"))
            except (OSError, ValueError):
                continue
            if is_row(data, cid):
                rows[cid] = data
        return rows

    def put(self, row: Mapping[str, Any]) -> Path:
        """Write one row file atomically (strict JSON)."""
        return write_text(self.row_path(row["case_id"]), json_text(row, indent=None))

    def write_table(self, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Rewrite ``results.parquet`` atomically from ``rows``."""
        frame = rows_frame(rows)
        return write_atomic(
            self.table_path, lambda f: frame.to_parquet(f, index=False), binary=True
        )


def prepare_writer() -> None:
    """Import everything :meth:`ResultStore.write_table` needs, before any case runs.

    An interrupt that lands inside a lazy first import leaves a half-imported
    module behind, and the interrupt handler's own table write would then fail.
    """
    import pandas as pd
    import pyarrow.parquet  # noqa: F401  the engine to_parquet loads lazily

    pd.io.parquet.get_engine("auto")


def rows_frame(rows: Sequence[Mapping[str, Any]]):
    """A ``pandas.DataFrame`` of rows: inputs, status columns, then metrics (first-seen order)."""
    import pandas as pd

    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    order = list(columns)
    if "software" in columns and "worker" in columns:  # first seen after the metrics
        order.remove("software")  # in a folder begun before rows recorded it
        order.insert(order.index("worker") + 1, "software")
    return pd.DataFrame.from_records(list(rows), columns=order)


@contextlib.contextmanager
def folder_lock(out_dir: str | Path) -> Iterator[Path]:
    """Hold the lock of a sweep's output folder while the sweep writes it.

    The lock is an ``flock`` on ``DIR/.sweep.lock``, which holds the owner's
    PID. The kernel drops the lock when its process dies, so a lock left by a
    dead process (a ``kill -9``) is simply taken over. A folder this call
    created is removed again if nothing but the lock was written in it.

    Raises:
        UserError: another live process holds the folder (its PID is named).
    """
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            raise UserError(
                f"another sweep (PID {other}) is writing to {out_dir}/; wait for it to end "
                "or give another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)
            if created and [p.name for p in out_dir.iterdir()] == [LOCK_NAME]:
                # Nothing was written (an unreachable scheduler): leave no folder behind;
                # a failure here (another process writing in) must not hide the real one.
                with contextlib.suppress(OSError):
                    path.unlink()
                    out_dir.rmdir()
    finally:
        os.close(fd)  # releases the flock


__all__ = ["LOCK_NAME", "ResultStore", "folder_lock", "prepare_writer", "rows_frame"]
