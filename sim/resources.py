"""What this machine can hold and how it is used: cores, available memory (for up-front
refusals), one BLAS thread, the garbage collector's reach; and the software its
numbers came from."""

from __future__ import annotations

import contextlib
import functools
import gc
import os
import platform
import sys
from collections.abc import Iterator
from typing import Any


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


def one_blas_thread() -> Any:
    """A context in which BLAS runs on one thread.

    Every run and every sweep case is computed this way, wherever it runs (Dask
    workers have one BLAS thread anyway; this process may not), so that a
    case's numbers are the same bits in-process and on any worker: a
    multi-threaded BLAS sums in another order. The matrices of a step are tiny,
    so nothing is lost, and BLAS threads would only spin against the
    simulation (measured: ``mj_step`` 30 % slower beside a 2-thread OpenBLAS).
    """
    return _blas_controller(len(sys.modules)).limit(limits=1, user_api="blas")


@functools.lru_cache(maxsize=1)
def _blas_controller(modules: int) -> Any:
    """threadpoolctl's view of the loaded thread pools, inspected again whenever the
    number of imported modules changes.

    Inspecting the loaded libraries costs ~1 ms (0.35 us a step of a 2 s run);
    a new BLAS (SciPy's own, say) arrives only with the import of an extension
    module, and that changes ``len(sys.modules)``, so it is never missed.

    Args:
        modules: ``len(sys.modules)`` now (the cache key).
    """
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


NUMERICAL_PACKAGES = ("mujoco", "numpy", "scipy")
"""The packages a run's numbers depend on, beside Python (MuJoCo steps the car, numpy
and SciPy do the linear model, the filters and the metrics)."""


@contextlib.contextmanager
def gc_frozen() -> Iterator[None]:
    """The objects alive now out of the garbage collector's reach for the block
    (``gc.freeze``), and back within it after, where this is the outermost such block.

    A full collection walks every object alive: after the imports of a sweep or a
    study (pandas, matplotlib, MuJoCo, Dask: 0.1-0.26 million objects) one takes
    0.11-0.16 s, measured, and lands where it lands (in the last step of a sweep,
    in a worker's case). Frozen, the imports' objects are skipped. It is also
    Python's advice before a fork: no collection in a child writes to the objects
    it inherited (copying their pages). A block inside another freezes what was
    made since (a cluster's objects before its workers fork) and leaves the
    unfreezing to the outer block (counted here, not read off ``gc``: a process forked
    inside a block inherits that count, and its blocks never thaw what it inherited).
    """
    global _frozen_depth
    _frozen_depth += 1
    gc.freeze()
    try:
        yield
    finally:
        _frozen_depth -= 1
        if _frozen_depth == 0:
            gc.unfreeze()


_frozen_depth = 0
"""How many :func:`gc_frozen` blocks this process is inside."""


@functools.cache
def software_versions() -> dict[str, str]:
    """Python's and :data:`NUMERICAL_PACKAGES`' versions, as installed: what a result's
    bits hold for (``metrics.json``'s ``software``, ``docs/results.md``, every
    benchmark's line). Unpinned dependencies move: MuJoCo 4.2 steps the paper's car
    in 0.6 of 3.17's time, so a figure from another release is not comparable."""
    from importlib.metadata import version

    return {"python": platform.python_version()} | {
        name: version(name) for name in NUMERICAL_PACKAGES
    }


def software_label() -> str:
    """:func:`software_versions` in words: ``"Python 3.11.7, MuJoCo 4.2.0, numpy 2.4.6,
    SciPy 1.17.1"`` (a sweep row's ``software``, the line in ``docs/results.md``)."""
    v = software_versions()
    return f"Python {v['python']}, MuJoCo {v['mujoco']}, numpy {v['numpy']}, SciPy {v['scipy']}"
