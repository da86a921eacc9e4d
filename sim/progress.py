"""A small text progress bar on stderr (no dependency, silent when not a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Progress over ``total`` items: ``advance(label)`` after each.

    On a terminal it redraws one line; elsewhere (CI, pipes) it prints one
    line per item so logs stay readable.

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
        self.done = min(self.done + count, self.total)
        if not self.enabled:
            return
        width = 28
        filled = round(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        elapsed = time.perf_counter() - self.start
        line = f"{self.title} [{bar}] {self.done}/{self.total} {elapsed:5.1f}s {label}"
        if self._tty:
            end = "\n" if self.done == self.total else ""
            self.stream.write("\r\x1b[2K" + line + end)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
