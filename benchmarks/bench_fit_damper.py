"""Round-trip errors and fit time of both damper models on rig data with 2 % noise.

For each model: rig records of the project's device (the default rig: every
level x 2, 3.5, 5 Hz x 5, 10 mm, two cycles, 2 kHz) with 2 % force noise,
seed 1, are fitted; validation records at other frequencies (2.5, 4.5 Hz),
amplitude (7.5 mm) and levels between the fitted ones, seed 2, are
predicted. Prints one JSON line per model:

* ``fit_rms_rel`` / ``validate_rms_rel``: RMS force error over RMS measured
  force (the noise alone gives 0.02);
* ``validate_vs_noise_free_rel``: the same against the noise-free forces of
  the device that made the data, the round-trip error proper;
* ``fit_seconds`` (wall) and ``fit_cpu_seconds`` (processor; quote this on a
  loaded machine), ``nfev``.

Run: ``PYTHONPATH=. python benchmarks/bench_fit_damper.py``.
"""

from __future__ import annotations

import json

import numpy as np

from models import damper_fit as df
from models.mr_damper import MRDamperParams, SpencerParams
from sim.resources import software_versions
from sim.rig import rig_records

CASES = {
    "algebraic": (MRDamperParams(), (0.25, 1.25, 1.75)),
    "bouc-wen": (SpencerParams.published(), (0.5, 1.0, 2.0)),
}


def main() -> None:
    for model, (params, levels) in CASES.items():
        records, _ = rig_records(params, noise=0.02, seed=1)
        val, clean = rig_records(params, frequencies=(2.5, 4.5), amplitudes=(0.0075,),
                                 levels=levels, noise=0.02, seed=2)  # fmt: skip
        result = df.fit(records, model=model)
        pred = df.predict(result.params, val)
        err = np.concatenate(pred) - np.concatenate(clean)
        truth_rms = np.sqrt(np.mean(np.concatenate(clean) ** 2))
        print(json.dumps({
            "benchmark": "fit_damper", "model": model, "samples": result.samples,
            "records": result.records, "fit_rms_rel": result.rms_rel,
            "validate_rms_rel": df.rms_error(pred, val)[1],
            "validate_vs_noise_free_rel": float(np.sqrt(np.mean(err**2)) / truth_rms),
            "fit_seconds": result.seconds, "fit_cpu_seconds": result.cpu_seconds,
            "nfev": result.nfev, "software": software_versions(),
        }))  # fmt: skip


if __name__ == "__main__":
    main()
