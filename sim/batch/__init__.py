"""Many cars at once: N scenarios advanced in lockstep, on the MuJoCo or the linear plant.

:func:`simulate_batch` returns one :class:`sim.runner.Trajectory` per scenario,
equal to :func:`sim.scenario.simulate` of that scenario alone, bit for bit on
both plants (tested), the tyre and stop forces included (each plant's
``element_forces``, as the runner records them) and the MR coil current. The
``lumped`` engine runs car by car inside the batch, through its own single
plant: equal by construction, not faster.
:func:`batch_metrics` runs the same loop but keeps only a short window of
steps at a time (:data:`CHUNK_STEPS`, fewer for many cars:
``CHUNK_CAR_STEPS``, so the window stays in cache) and folds it into running
sums: about 0.1 MB a car whatever the duration (plus about 0.5 MB for each
MuJoCo ``MjData``, 64 of them reused block after block), against 5 MB a car
for 10 s of full trajectories (``benchmarks/bench_batch.py``); it returns what
:func:`sim.metrics.trajectory_metrics` would, the same typed
:class:`sim.metrics.TrajectoryMetrics` (to 1e-12, tested; the validity shares
``tyre_off_road`` and ``stop_contact`` are counts of the same samples: equal).

How a batch is grouped:

* **Lockstep**: cars advance together when they share the timestep, the
  step count and the control period; a call with several of these runs
  one lockstep loop per group (:func:`lockstep_groups`).
* **Plant**: per car on MuJoCo (one ``MjModel`` per distinct vehicle and
  topology, one ``MjData`` per car), in blocks of ``MUJOCO_BLOCK`` (64) cars
  that run their whole duration one block after the other (1024 ``MjData``
  stepped in lockstep miss the cache: 20 % slower); stacked on the linear
  plant (one state array of all cars).
* **Controller**: by class and the options that select code (e.g. the
  skyhook ``variant``); the numeric options (gains, scale factors) are
  stacked to (G, 4) or (G, 1) and the controller's own ``command`` runs on
  the stacked observation (numpy broadcasting: :data:`STACKED_OPTIONS`); the
  fuzzy controller runs compiled. A controller without a stacked form
  (``lqr``, or any other object) runs car by car, which is exact for every
  controller.
* **Damper**: by mode and topology; ``ideal`` and ``clipped`` are
  elementwise, ``mr`` has a compiled stacked form here (:class:`StackedMR`)
  with the scalar path's arithmetic; topology ``replace``
  (:class:`models.damper.ReplacingDamper`) stacks its demand ``u - c_s d'``
  in front of the stacked inner mode, grouped also by ``adds_to_passive``;
  any other damper object (a Bouc-Wen device file) runs car by car.

The compiled parts (:mod:`sim.batch.kernels`, numba, imported by the batch
only: 0.5-0.8 s a process) are each their reference's operations in the
same order: the fuzzy surface lookup and the MR damper (the C library's
``tanh``, which ``math.tanh`` is; ``numpy.tanh`` differs in the last bit),
each car's step and observation through MuJoCo's ``mj_step`` and the BLAS
``dgemv`` that numpy's ``dot`` calls (found in numpy's own library and
checked against ``dot`` at set-up; without it the plants fall back to a Python
loop over the MuJoCo cars and one stacked product per linear vehicle, the
latter equal to rounding: 2e-13 relative, its MR current 4e-11). A linear car's
step is one ``dgemv``: its matrix also gives the extensions and their rates
(``LinearCar._step_ext_map``, as the single car steps). A lockstep group of
cars under one law of :data:`sim.batch.kernels.LAWS` (every controller but LQR)
through one mode of ``DAMPERS`` (``mr``, ``ideal``, ``clipped``, parallel or
``replace``) runs each window in compiled calls of up
to ``FUSED_PART_STEPS`` (1000) steps, so that a Ctrl-C stops it within one:
on MuJoCo car after car, so each ``MjData`` stays in cache over the part; on
the linear plant step after step over all cars (no Python between the steps).

:func:`simulate_compiled` runs one scenario as a batch of one, where its group
runs in those compiled calls: :func:`sim.scenario.simulate`'s compiled loop
(which it takes for the fuzzy controller through the MR damper only: its
ski-rental rule counts the steps that loop saves, and ``reproduce``'s other
runs must not make it load numba).

Why MuJoCo steps in a loop over ``MjData`` rather than through
``mujoco.rollout``: rollout's state is ``mjSTATE_FULLPHYSICS``, which leaves
out ``qacc``; the trajectory's accelerations (and the ADD controllers'
input) are MuJoCo's RK4 step-average ``qacc``, which ``(v1 - v0) / dt`` equals
only to rounding, so a rollout batch cannot equal the single run bit for bit.
The loop costs ``benchmarks/bench_batch.py``'s ``mujoco_batch_ratio`` over a
bare ``mj_step`` loop; rollout's figures are in that benchmark too.

The lumped engine (``sim/lumped_engine.py``) could join stacked by a plant
class with the methods of :class:`_LinearBatch` (``reset``, ``advance``,
``warnings``, ``warned``, ``signals``, ``recorded``, ``cars``) and a line in
:func:`_make_plant`: its nonlinear elements are elementwise on (N, 4) arrays;
its RK4 stages would then be (N, 14) products, equal to the single run's only
to rounding. Until then it runs car by car (:data:`BATCH_ENGINES`).
"""

from sim.batch.loop import (
    BATCH_ENGINES,
    batch_metrics,
    compiled_loop_cached,
    lockstep_groups,
    simulate_batch,
    simulate_compiled,
)
from sim.batch.stacked import CHUNK_CAR_STEPS, CHUNK_STEPS, STACKED_OPTIONS, StackedMR

__all__ = [
    "BATCH_ENGINES",
    "CHUNK_CAR_STEPS",
    "CHUNK_STEPS",
    "STACKED_OPTIONS",
    "StackedMR",
    "batch_metrics",
    "compiled_loop_cached",
    "lockstep_groups",
    "simulate_batch",
    "simulate_compiled",
]
