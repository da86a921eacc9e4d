"""A small text progress bar on stderr (no dependency; off a terminal, a line at most every
:data:`LOG_EVERY_S` and the last)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

LOG_EVERY_S = 30.0
"""Off a terminal, the least time between two progress lines, s."""


class Progress:
    """Progress over ``total`` items: ``advance(label)`` after each.

    On a terminal it redraws one line; elsewhere (CI, pipes, a redirected
    stderr) it writes a line at most every :data:`LOG_EVERY_S` seconds and the
    one that finishes, so a log gets the count and the time, not one bar per
    update, and a long sweep or tune logged to a file still shows it moving.

    Args:
        total: number of items.
        title: what is being done.
        stream: where to draw (default stderr).
        enabled: draw at all.
    """

    def __init__(
        self, total: int, title: str, *, stream: TextIO | None = None, enabled: bool = True
    ) -> None:
        self.total = max(int(total), 1)
        self.title = title
        self.done = 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._logged = self.start  # off a terminal: when a line was last written

    def advance(self, label: str = "", count: int = 1) -> None:
        """Mark ``count`` more items done, the last one described by ``label``."""
        before, self.done = self.done, min(self.done + count, self.total)
        finished = self.done == self.total
        now = time.perf_counter()
        due = before < self.total if finished else now - self._logged >= LOG_EVERY_S
        if not self.enabled or not (self._tty or due):
            return  # off a terminal: a line now and then, and the one that finishes
        self._logged = now
        width = 28
        filled = round(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        elapsed = now - self.start
        line = f"{self.title} [{bar}] {self.done}/{self.total} {elapsed:5.1f}s {label}"
        if self._tty:
            self.stream.write("\r\x1b[2K" + line + ("\n" if finished else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
