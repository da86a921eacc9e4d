"""Cost of one four-corner fuzzy-controller call: ours against scikit-fuzzy.

Both compute the same four outputs (FL, RL, FR, RR; front and rear domains)
for the same random inputs, in the same run. scikit-fuzzy is timed two ways,
and the faster is the baseline (the generous comparison):

* ``scalar``: two ``ControlSystemSimulation`` objects (front, rear) in
  physical units, four ``compute()`` calls per four-corner evaluation;
* ``array``: the same two objects fed the two front and the two rear corners
  as arrays, two ``compute()`` calls per evaluation.

Errors are fractions of each corner's output half-range ``k_u``, against the
exact :class:`controllers.fuzzy.MamdaniFIS`. Prints one JSON line.

Run: ``python benchmarks/bench_fuzzy.py`` (about 15 s).
"""

from __future__ import annotations

import json
import time
import warnings

import numpy as np

from controllers.fuzzy import FRONT_DOMAIN, REAR_DOMAIN, FuzzyController, skfuzzy_simulation
from models.conventions import IS_FRONT
from sim.resources import software_versions

OURS_CALLS = 20_000
SKFUZZY_CALLS = 6
SKFUZZY_POINTS = 601  # per universe; term vertices on samples (error ~1e-5 of half-range)
SEED = 20240601


def main() -> dict[str, float | int | str]:
    """Run the benchmark; return (and print) the result."""
    warnings.filterwarnings("ignore", category=DeprecationWarning)  # skfuzzy on numpy 2
    rng = np.random.default_rng(SEED)

    t0 = time.perf_counter()
    ctl = FuzzyController.paper()
    build_s = time.perf_counter() - t0
    # inputs up to 1.2 x the domain, so some corners saturate
    e = rng.uniform(-1.2, 1.2, (OURS_CALLS, 4)) * ctl.ke
    ec = rng.uniform(-1.2, 1.2, (OURS_CALLS, 4)) * ctl.kec

    force = ctl.force
    ours_s = []
    for _ in range(3):
        t0 = time.perf_counter()
        for a, b in zip(e, ec, strict=True):
            force(a, b)
        ours_s.append((time.perf_counter() - t0) / OURS_CALLS)
    ours = min(ours_s)
    fast = np.array([force(a, b) for a, b in zip(e, ec, strict=True)])
    exact = ctl.force_reference(e, ec)
    max_error = float(np.max(np.abs(fast - exact) / ctl.ku))
    # plus a dense normalised grid through the hot path (corner FL and RL domains)
    g = np.linspace(-1.0, 1.0, 301) + 1e-3
    ge, gec = np.meshgrid(g, g, indexing="ij")
    grid_e = np.repeat(ge.ravel()[:, None], 4, axis=1) * ctl.ke
    grid_ec = np.repeat(gec.ravel()[:, None], 4, axis=1) * ctl.kec
    grid_fast = np.array([force(a, b) for a, b in zip(grid_e, grid_ec, strict=True)])
    grid_exact = ctl.force_reference(grid_e, grid_ec)
    max_error = max(max_error, float(np.max(np.abs(grid_fast - grid_exact) / ctl.ku)))

    sims = {
        front: skfuzzy_simulation(ke=d[0], kec=d[1], ku=d[2], points=SKFUZZY_POINTS)
        for front, d in ((True, FRONT_DOMAIN), (False, REAR_DOMAIN))
    }
    array_sims = {
        front: skfuzzy_simulation(ke=d[0], kec=d[1], ku=d[2], points=SKFUZZY_POINTS)
        for front, d in ((True, FRONT_DOMAIN), (False, REAR_DOMAIN))
    }
    front_idx = np.flatnonzero(IS_FRONT)
    rear_idx = np.flatnonzero(~np.asarray(IS_FRONT))
    sk_out = np.empty((SKFUZZY_CALLS, 4))
    t0 = time.perf_counter()
    for k in range(SKFUZZY_CALLS):
        for i in range(4):
            sim = sims[IS_FRONT[i]]
            sim.input["e"] = float(e[k, i])
            sim.input["ec"] = float(ec[k, i])
            sim.compute()
            sk_out[k, i] = sim.output["u"]
    scalar = (time.perf_counter() - t0) / SKFUZZY_CALLS
    sk_arr = np.empty((SKFUZZY_CALLS, 4))
    t0 = time.perf_counter()
    for k in range(SKFUZZY_CALLS):
        for idx, front in ((front_idx, True), (rear_idx, False)):
            sim = array_sims[front]
            sim.input["e"] = e[k, idx]
            sim.input["ec"] = ec[k, idx]
            sim.compute()
            sk_arr[k, idx] = sim.output["u"]
    array = (time.perf_counter() - t0) / SKFUZZY_CALLS
    sk_err = float(
        np.max(np.abs(np.concatenate((sk_out, sk_arr)) - np.tile(exact[:SKFUZZY_CALLS], (2, 1)))
               / ctl.ku)
    )  # fmt: skip

    baseline = min(scalar, array)
    result: dict[str, float | int | str] = {
        "benchmark": "fuzzy_force_4_corners",
        "speedup": round(baseline / ours, 1),
        "max_error": max_error,
        "ours_us_per_call": round(ours * 1e6, 3),
        "skfuzzy_us_per_call": round(baseline * 1e6, 1),
        "skfuzzy_scalar_us_per_call": round(scalar * 1e6, 1),
        "skfuzzy_array_us_per_call": round(array * 1e6, 1),
        "skfuzzy_max_error": sk_err,
        "table_size": ctl.surface.n,
        "table_build_s": round(build_s, 3),
        "skfuzzy_universe_points": SKFUZZY_POINTS,
        "ours_calls": OURS_CALLS,
        "skfuzzy_calls": SKFUZZY_CALLS,
    }
    print(json.dumps(result | {"software": software_versions()}))
    return result


if __name__ == "__main__":
    main()
