"""Sweep throughput: the same cases serially in this process and on a 2-worker local cluster.

Both runs go through :func:`sim.sweep.run_sweep` (row files, the parquet
table and the league included), into separate temporary folders, in the same
process, one after the other:

* ``serial``: ``workers=0``, in this process, the cases in batches of
  :data:`sim.sweep.case.BATCH_CASES` through :func:`sim.sweep.case.run_cases`
  (one :func:`sim.batch.batch_metrics` call each; its imports warmed first,
  which favours the serial run). ``serial_s`` is its wall time, the clock
  every speedup divides (``serial_cpu_s`` beside it: the difference is the
  waits on the row files, the table and the figure, and what the shared
  machine took from it);
* ``parallel``: a ``LocalCluster`` of 2 worker processes, one thread each,
  each Dask task one such batch (the same batches as the serial run).
  ``startup_s`` is starting the cluster (``distributed``'s import included;
  its workers forked from this process, see :func:`sim.sweep.dask_client`)
  and a warm-up call on each. ``speedup`` is end to end, the first run after
  the start: ``serial_s / (startup_s + parallel_s)`` with ``parallel_s`` that
  run's time. With ``--warm`` the whole sweep runs once more on the same
  cluster (``parallel_runs_s``), and ``speedup_warm`` is that run's, on the
  cluster already up (one run, not the best of several: the serial side has
  one run); it adds 10 s, and is off by default to keep the benchmark under a
  minute.

The metrics of the serial run and of every parallel run are compared bit for
bit (``identical``). Prints
one JSON line; ``case_s_serial`` and ``case_s_on_workers`` are the mean time
of one case alone and with both cores busy, ``worker_rss_mib`` the resident
memory of each worker after the run, ``fuzzy_table_s_per_worker`` the one-off
cost a sweep with a ``fuzzy`` case adds to each worker's start (its lookup
table, built once per process; the grid here leaves ``fuzzy`` out so that the
start-up measured is the cluster's own).

``cpu_ceiling`` is what two processes of a plain Python loop get from the
machine over what one gets, read where the speedup's two clocks ran: the loop
alone :data:`SPINS` times just before and just after the serial run, two at
once as often just before and just after the end-to-end parallel run
(``spin_s``), ``2 alone / together`` of their fastest (a pair's time is its
slower loop's). On two free cores of a steady machine it is 2.0 and no sweep
beats it. The development VM's host moves between fast and slow spells (a
bare ``mj_step`` loop reads 26 us, then 42 us for a while, with no steal time
shown), so the serial and the parallel run may meet different spells, and the
ceiling read around each moves with the speedup (above 2 where the parallel
run met the faster spell). A disturbance only ever slows a loop, so the
fastest of each side is the machine's own figure: the medians used before
(``cpu_ceiling_median``, still printed) read 2.54 once, when three of the six
lone loops ran 1.7 times slower than the other three and every pair, which no
two cores give. A ceiling read in turns
of its own, apart from the sweep, compared the speedup with a third state of
the host (0.78-1.27 of it in one run). Where the host changes spells inside
a phase the spins around it miss part of that, and no reading of the ceiling
taken outside the phase catches it.

``speedup_of_ceiling`` is the end-to-end speedup over it (floor 0.9).

Two processes of a pure-Python loop contend for nothing but the cores; two
processes of MuJoCo cases also share the caches and the memory bus (on the
development VM a case costs 5-13 % more CPU time beside another on a steady
host, up to 30 % more in a slow spell). So the benchmark also runs the sweep's
own batches on 2 plain ``multiprocessing`` processes forked from this one (no
Dask, no row files), just before the cluster starts, so that the two meet the
same spell of the host as nearly as they can:
``plain_2_process_s``, ``plain_speedup`` (serial over it) and
``speedup_of_plain`` (its time over the cluster's, start-up included): what
Dask and the sweep's bookkeeping cost against the best two processes do with
the same work.

Run: ``python benchmarks/bench_sweep.py [--warm]`` (30-35 s on 2 cores since the
compiled windows run every law, 50-60 s before; ``--warm`` adds a sweep on the cluster).
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import tempfile
import time
from typing import Any

import pandas as pd

from sim.resources import software_versions
from sim.sweep import Sweep, dask_client, run_sweep, sweep_from_mapping
from sim.sweep.case import BATCH_CASES, run_cases, sweep_tasks
from sim.sweep.league import write_league

WORKERS = 2
SPINS = 3  # spin loops on each side of a phase
SWEEP = {
    "sweep": {"engine": "mujoco", "duration": 8.0, "settle": 2.0},
    "grid": {
        "controller": ["passive", "skyhook", "add", "sh_add", "lqr"],
        "damper": ["ideal", "clipped", "mr"],
        "road_class": ["A", "B", "C", "D"],
        "speed": [20.0],
        "seed": [0],
    },
}  # 4 x (1 + 3 x 3 + 1) = 44 MuJoCo cases of about 0.22 CPU seconds each (compiled windows)


def _warm() -> int:
    """Import everything a case needs (run on each worker, and once here)."""
    import sim.linear_engine
    import sim.metrics
    import sim.mujoco_engine
    import sim.sweep  # noqa: F401

    return os.getpid()


def _fuzzy_table_s() -> float:
    """Time to build the fuzzy controller's lookup table afresh in this process, s."""
    from controllers import fuzzy

    fuzzy._compiled_table.cache_clear()
    t0 = time.perf_counter()
    fuzzy.FuzzyController.paper()
    return time.perf_counter() - t0


def _spin(_: object = None) -> float:
    """A pure-Python loop of about a quarter of a second; returns its time, s."""
    t0 = time.perf_counter()
    x = 0
    for i in range(8_000_000):
        x += i
    return time.perf_counter() - t0


class Spins:
    """Two forked processes that time :func:`_spin`, one alone or both at once: what
    the machine gives one process, and each of two, at that moment."""

    def __enter__(self) -> Spins:
        import multiprocessing

        # forked: a spawned pair imported this file afresh, 1.5 s of the minute
        self._pool = multiprocessing.get_context("fork").Pool(WORKERS)
        self._pool.map(_spin, range(WORKERS))  # start-up and a warm loop
        return self

    def __exit__(self, *exc: object) -> None:
        self._pool.terminate()

    def alone(self) -> list[float]:
        return [self._pool.apply(_spin) for _ in range(SPINS)]

    def together(self) -> list[float]:
        return [max(self._pool.map(_spin, range(WORKERS), chunksize=1)) for _ in range(SPINS)]


def _plain_chunk(chunk: list) -> list:
    """One batch of cases in a plain worker process: its rows."""
    return run_cases(chunk)


def plain_parallel_s(sweep: Sweep) -> float:
    """Seconds for the sweep's batches on 2 plain processes (``multiprocessing``, forked
    from this one: no Dask, no row files): the same work as the sweep's tasks, so the
    ceiling of what any scheduler gets from this machine for these cases."""
    import multiprocessing

    chunks = sweep_tasks(sweep.cases, BATCH_CASES)  # the sweep's own tasks
    t0 = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(WORKERS) as pool:
        rows = [r for chunk in pool.imap(_plain_chunk, chunks) for r in chunk]
    assert all(r["status"] == "ok" for r in rows), "a case failed"
    return time.perf_counter() - t0


def _rss_mib() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def main(*, warm: bool = False) -> dict[str, Any]:
    """Run the benchmark; return (and print) the result.

    Args:
        warm: also run the sweep a second time on the cluster already up
            (``speedup_warm``, ``cases_per_s_warm``).
    """
    runs_on_cluster = 2 if warm else 1  # the first is end to end
    sweep = sweep_from_mapping(SWEEP, source="bench_sweep")
    _warm()
    # The serial process pays no first-call cost either: every kind of case once,
    # briefly (the batch's compiled kernels load per signature on first use; the
    # workers, forked after this, inherit them), and the league (matplotlib's
    # import and first figure, 0.35 s, would otherwise fall to the serial run alone).
    warm_rows, signatures = [], set()
    for chunk in sweep_tasks(sweep.cases, BATCH_CASES):
        signature = tuple((c.scenario.controller, c.scenario.damper) for c in chunk)
        if signature not in signatures:  # one batch of each kind is enough
            signatures.add(signature)
            warm_rows += run_cases([dataclasses.replace(c, scenario=c.scenario.replace(
                duration=0.05, settle=0.0)) for c in chunk])  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        write_league(warm_rows, tmp, title="warm-up")
    alone, together = [], []  # the spin loop's seconds around each phase
    with Spins() as spins, tempfile.TemporaryDirectory() as tmp:
        alone += spins.alone()
        t0, c0 = time.perf_counter(), time.process_time()
        serial = run_sweep(sweep, f"{tmp}/serial", workers=0, show_progress=False)
        serial_s, serial_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        alone += spins.alone()

        plain_s = plain_parallel_s(sweep)  # next to the end-to-end run: the same spell
        together += spins.together()
        t0 = time.perf_counter()
        with dask_client(workers=WORKERS) as client:
            client.run(_warm)
            startup_s = time.perf_counter() - t0
            reports, parallel_runs = [], []
            for k in range(runs_on_cluster):
                t1 = time.perf_counter()
                reports.append(
                    run_sweep(sweep, f"{tmp}/parallel{k}", client=client, show_progress=False)
                )
                parallel_runs.append(time.perf_counter() - t1)
                if k == 0:  # the end-to-end run bracketed (the workers idle meanwhile)
                    together += spins.together()
            parallel_s = parallel_runs[0]  # end to end: the first run after the start
            rss = sorted(client.run(_rss_mib).values())
            fuzzy_s = max(client.run(_fuzzy_table_s).values())
        a = pd.read_parquet(f"{tmp}/serial/results.parquet")
        runs = [
            pd.read_parquet(f"{tmp}/parallel{k}/results.parquet") for k in range(runs_on_cluster)
        ]
    metrics = [c for c in a.columns if a[c].dtype == float and c not in ("wall_s", "speed")]
    assert all(r.ok == len(sweep.cases) for r in (serial, *reports)), "a case failed"
    b = runs[0]
    ceiling = WORKERS * min(alone) / min(together)
    speedup = serial_s / (startup_s + parallel_s)
    result = {
        "cases": len(sweep.cases),
        "workers": WORKERS,
        "cpus": os.cpu_count(),
        "case_s_serial": round(float(a["wall_s"].mean()), 3),
        "case_s_on_workers": round(float(b["wall_s"].mean()), 3),
        "serial_s": round(serial_s, 2),
        "serial_cpu_s": round(serial_cpu_s, 2),
        "startup_s": round(startup_s, 2),
        "parallel_s": round(parallel_s, 2),
        "speedup": round(speedup, 3),
        "cases_per_s": round(len(sweep.cases) / (startup_s + parallel_s), 3),
        "worker_rss_mib": [round(x) for x in rss],
        "fuzzy_table_s_per_worker": round(fuzzy_s, 2),
        "spin_s": {
            k: [round(t, 3) for t in v] for k, v in (("alone", alone), ("together", together))
        },
        "cpu_ceiling": round(ceiling, 3),
        "cpu_ceiling_median": round(
            WORKERS * statistics.median(alone) / statistics.median(together), 3
        ),
        "speedup_of_ceiling": round(speedup / ceiling, 3),
        "plain_2_process_s": round(plain_s, 2),
        "plain_speedup": round(serial_s / plain_s, 3),
        "speedup_of_plain": round(plain_s / (startup_s + parallel_s), 3),
        "identical": all(bool(a[metrics].equals(r[metrics])) for r in runs),
    }
    if warm:
        result |= {
            "parallel_runs_s": [round(t, 2) for t in parallel_runs],
            "speedup_warm": round(serial_s / parallel_runs[-1], 3),
            "cases_per_s_warm": round(len(sweep.cases) / parallel_runs[-1], 3),
        }
    print(json.dumps(result | {"software": software_versions()}))
    return result


if __name__ == "__main__":  # the local cluster's worker processes import this file
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm", action="store_true", help="also time a second run on the cluster")
    main(warm=parser.parse_args().warm)
