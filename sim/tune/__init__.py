"""``suspension tune``: multi-objective tuning of the controllers on Optuna and Dask.

One module per concern: :mod:`~sim.tune.schema` (the tune file),
:mod:`~sim.tune.spaces` (search spaces), :mod:`~sim.tune.objective` (one
trial's evaluation and its objectives), :mod:`~sim.tune.cluster` (where
evaluations run), :mod:`~sim.tune.study` (the Optuna studies, resumable),
:mod:`~sim.tune.report` (trials table, fronts, picks, report). See
``docs/tuning.md``.
"""

from sim.tune.report import load_tuned_controller
from sim.tune.schema import Tune, load_tune, tune_from_mapping
from sim.tune.study import TuneInterrupted, TuneReport, run_tune

__all__ = [
    "Tune",
    "TuneInterrupted",
    "TuneReport",
    "load_tune",
    "load_tuned_controller",
    "run_tune",
    "tune_from_mapping",
]
