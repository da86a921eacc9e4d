"""What this machine can hold: cores and available memory (for up-front refusals)."""

from __future__ import annotations

import os


def cores() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def available_memory() -> int | None:
    """Memory available for new allocations, bytes (Linux ``MemAvailable``; ``None``: unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def gib(n_bytes: float) -> str:
    """``n_bytes`` as ``"1.2 GiB"``."""
    return f"{n_bytes / 2**30:.1f} GiB"
