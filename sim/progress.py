"""A small text progress bar on stderr (no dependency; only its last line when not a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Progress over ``total`` items: ``advance(label)`` after each.

    On a terminal it redraws one line; elsewhere (CI, pipes, a redirected
    stderr) it writes only the last line, once every item is done, so a log
    gets the count and the time, not one bar per update.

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

    def advance(self, label: str = "", count: int = 1) -> None:
        """Mark ``count`` more items done, the last one described by ``label``."""
        before, self.done = self.done, min(self.done + count, self.total)
        finished = self.done == self.total
        if not self.enabled or not (self._tty or (finished and before < self.total)):
            return  # off a terminal: the line that finishes, once
        width = 28
        filled = round(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        elapsed = time.perf_counter() - self.start
        line = f"{self.title} [{bar}] {self.done}/{self.total} {elapsed:5.1f}s {label}"
        if self._tty:
            self.stream.write("\r\x1b[2K" + line + ("\n" if finished else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
