"""The machine's resources: one BLAS thread in every run, whatever was loaded when."""

from __future__ import annotations

import gc
import sys
import types
import weakref

import pytest

from helpers import fresh_python
from sim import resources
from sim.resources import gc_frozen, one_blas_thread

LATE_BLAS = """
import json, sys
import numpy
from threadpoolctl import threadpool_info
from sim.resources import gc_frozen, one_blas_thread
assert "scipy" not in sys.modules  # sim.resources loads no SciPy

with one_blas_thread():  # inspects what is loaded now: numpy's BLAS only
    pass
import scipy.linalg  # SciPy's own BLAS, loaded after that first inspection
with one_blas_thread():
    inside = [(p["filepath"], p["num_threads"]) for p in threadpool_info()
              if p["user_api"] == "blas"]
print(json.dumps(inside))
"""


def test_a_blas_loaded_after_the_first_call_is_limited_too() -> None:
    """The cached view of the thread pools is renewed when an import adds modules:
    SciPy's BLAS, loaded after the first call, runs on one thread in the second.
    Every pool starts at two threads, so one thread inside shows the limit even on
    a one-core machine."""
    import json

    inside = json.loads(fresh_python(LATE_BLAS, OPENBLAS_NUM_THREADS="2"))
    assert any("scipy.libs" in path for path, _ in inside), inside  # SciPy's, not numpy's
    assert all(threads == 1 for _, threads in inside), inside


def test_the_pool_view_is_reused_until_a_module_is_imported(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Unchanged ``sys.modules``: one inspection serves every run (it costs ~1 ms);
    one more module: a fresh inspection."""
    with one_blas_thread():
        pass
    first = resources._blas_controller(len(sys.modules))
    with one_blas_thread():
        pass
    assert resources._blas_controller(len(sys.modules)) is first
    monkeypatch.setitem(sys.modules, "_a_module_imported_late", types.ModuleType("late"))
    with one_blas_thread():
        pass
    assert resources._blas_controller(len(sys.modules)) is not first


def test_the_limit_is_lifted_on_exit() -> None:
    """Outside the context the pools have their own thread counts back."""
    from threadpoolctl import threadpool_info

    before = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    with one_blas_thread():
        during = {p["filepath"]: p["num_threads"] for p in threadpool_info()
                  if p["user_api"] == "blas"}  # fmt: skip
    after = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    assert set(during.values()) == {1}
    assert after == before


def test_the_software_versions_are_the_ones_imported() -> None:
    """What ``metrics.json``, ``docs/results.md`` and the benchmarks record is what
    this process runs: Python's and each numerical package's own version string."""
    import platform

    import mujoco
    import numpy
    import scipy

    assert resources.software_versions() == {
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }


class _Node:
    """A cycle's member: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


def test_frozen_objects_are_skipped_until_the_outermost_block_ends() -> None:
    # A cycle made garbage before the block and one made inside it: a collection
    # inside frees the second only (what it skips is the point: the imports' 10^5
    # objects); an inner block freezes what was made since and leaves the thawing
    # to the outer one; after the outer block the first cycle is collected too and
    # nothing stays frozen, an exception or not.
    gc.collect()
    assert gc.get_freeze_count() == 0
    before = _Node()
    old = weakref.ref(before)
    del before
    with gc_frozen():
        frozen = gc.get_freeze_count()
        assert frozen > 0
        _Node()  # garbage made since the outer freeze
        with gc_frozen():
            assert gc.get_freeze_count() > frozen
        assert gc.get_freeze_count() > frozen  # the inner block did not thaw
        inside = _Node()
        new = weakref.ref(inside)
        del inside
        gc.collect()
        assert old() is not None  # frozen: out of the collector's reach
        assert new() is None  # made after the freezes: collected
    gc.collect()
    assert old() is None
    assert gc.get_freeze_count() == 0
    with pytest.raises(RuntimeError), gc_frozen():
        raise RuntimeError("a failure inside")
    assert gc.get_freeze_count() == 0
