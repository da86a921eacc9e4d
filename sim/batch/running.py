"""Metrics of a batch folded step window by step window (the metrics-only mode)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from models.errors import UserError
from models.linear import FullCarLinear
from models.params import VehicleParams
from sim.metrics import TrajectoryMetrics, comfort_band, wk_sos

# --------------------------------------------------------------------------- metrics

_PER_CAR = ("acc2", "wk2", "wk4", "pitch2", "roll2")
"""Running sums per car: of squares of the body accelerations, and of Wk's fourth power."""
_PER_CORNER = ("ext2_4", "tyre2_4", "load2_4", "force2_4", "power_4", "off_4", "stop_4")
"""Running sums per corner: squares, the damper power, the validity counts."""


class _RunningMetrics:
    """:func:`sim.metrics.trajectory_metrics` of N cars from windows of their record,
    each window laid out step by step, (m, N, ...), as the batch records it.

    Sums of squares, fourth powers, maxima and sums per car, and the ISO 2631
    Wk filter carried across windows by its state: the same quantities as the
    whole-record functions, summed in another order (1e-15 relative).
    """

    def __init__(self, vehicles: Sequence[VehicleParams], fs: float, settle: np.ndarray) -> None:
        n = len(vehicles)
        self.fs, self.settle = fs, settle
        self.sos = wk_sos(fs)
        self.zi = np.zeros((n, self.sos.shape[0], 2))  # the Wk filter's state per car
        loads = {v: FullCarLinear(v).static_loads()[1] for v in set(vehicles)}
        self.static = np.array([loads[v] for v in vehicles])  # (N, 4), N
        self.bump = np.array([v.bump_travel for v in vehicles])[:, None]  # (N, 1)
        self.rebound = np.array([v.rebound_travel for v in vehicles])[:, None]
        self.count = np.zeros(n)
        # The sums by name, views of two arrays the compiled fold writes (sim.batch.kernels).
        self._per_car, self._per_corner = np.zeros((n, len(_PER_CAR))), np.zeros((n, 7, 4))
        self.sums = {k: self._per_car[:, i] for i, k in enumerate(_PER_CAR)} | {
            k: self._per_corner[:, i] for i, k in enumerate(_PER_CORNER)
        }
        self._peak_acc, self._peak_ext = np.zeros(n), np.zeros((n, 4))
        self.peaks = {"acc": self._peak_acc, "ext_4": self._peak_ext}
        from sim.batch.kernels import fold_metrics  # numba: only here, not on import

        self._fold = fold_metrics

    def add(self, t: np.ndarray, sig: dict[str, np.ndarray]) -> None:
        """One window: ``t`` (m,), signals (m, N) or (m, N, 4), step by step down axis 0.

        One compiled pass (:func:`sim.batch.kernels.fold_metrics`): the Wk
        filter, the sums, counts and peaks; equal to :meth:`add_reference` to
        rounding (the same terms, summed in the same order but for numpy's
        pairwise sums; scipy's filter, compiled, may fuse its multiply-adds).
        """
        self._fold(
            t, self.settle, self.sos, self.zi, sig["acc"], sig["pitch"], sig["roll"], sig["ext"],
            sig["ext_rate"], sig["tyre"], sig["force"], sig["tyre_force"], self.static,
            self.bump[:, 0], self.rebound[:, 0], self.count, self._per_car, self._per_corner,
            self._peak_acc, self._peak_ext,
        )  # fmt: skip

    def add_reference(self, t: np.ndarray, sig: dict[str, np.ndarray]) -> None:
        """:meth:`add` in numpy and scipy (the plain form the compiled fold is tested against)."""
        import scipy.signal  # here only: 0.6 s of import that no batch needs

        zi = np.ascontiguousarray(self.zi.transpose(1, 2, 0))  # (S, 2, N): axis 0 filtered
        wk, zi = scipy.signal.sosfilt(self.sos, sig["acc"], axis=0, zi=zi)
        self.zi[:] = zi.transpose(2, 0, 1)
        w = (t[:, None] >= self.settle[None, :] - 1e-12).astype(float)  # (m, N)
        if not w.any():
            return
        s = self.sums
        if w.all():  # the whole window counts for every car (the common case): no weights
            self.count += w.shape[0]

            def total(x: np.ndarray) -> np.ndarray:
                return x.sum(axis=0)

            def squares(x: np.ndarray) -> np.ndarray:
                return np.einsum("i...,i...->...", x, x)

            def peak(x: np.ndarray) -> np.ndarray:
                return x.max(axis=0)
        else:  # 1.0 * x is x: the weighted sums equal the unweighted ones where w is 1
            self.count += w.sum(axis=0)

            def weights(x: np.ndarray) -> np.ndarray:
                return w if x.ndim == 2 else w[:, :, None]

            def total(x: np.ndarray) -> np.ndarray:
                return (weights(x) * x).sum(axis=0)

            def squares(x: np.ndarray) -> np.ndarray:
                return (weights(x) * x * x).sum(axis=0)

            def peak(x: np.ndarray) -> np.ndarray:
                return (weights(x) * x).max(axis=0)

        s["acc2"] += squares(sig["acc"])
        wk2 = wk * wk
        s["wk2"] += total(wk2)
        s["wk4"] += squares(wk2)
        s["pitch2"] += squares(sig["pitch"])
        s["roll2"] += squares(sig["roll"])
        # The dynamic tyre load is the recorded total tyre force less the static
        # load (sim.metrics.trajectory_metrics), and the validity shares count it.
        load = sig["tyre_force"] - self.static
        s["off_4"] += total((sig["tyre_force"] <= 0.0).astype(float))
        ext = sig["ext"]
        s["stop_4"] += total(((ext < -self.bump) | (ext > self.rebound)).astype(float))
        s["ext2_4"] += squares(ext)
        s["tyre2_4"] += squares(sig["tyre"])
        s["load2_4"] += squares(load)
        s["force2_4"] += squares(sig["force"])
        s["power_4"] += total(sig["force"] * sig["ext_rate"])
        np.maximum(self._peak_acc, peak(np.abs(sig["acc"])), out=self._peak_acc)
        np.maximum(self._peak_ext, peak(np.abs(ext)), out=self._peak_ext)

    def result(self, i: int, t_end: float) -> TrajectoryMetrics:
        from models.conventions import CORNERS

        c, s = self.count[i], self.sums
        if c < 2:
            raise UserError(
                f"metric window t >= {self.settle[i]} s holds no samples (run ends at {t_end})"
            )

        def corners(values: np.ndarray) -> dict[str, float]:
            return {k: float(v) for k, v in zip(CORNERS, values, strict=True)}

        wk_rms = math.sqrt(s["wk2"][i] / c)
        load_rms = np.sqrt(s["load2_4"][i] / c)
        off, stop = s["off_4"][i] / c, s["stop_4"][i] / c
        return TrajectoryMetrics(
            body_acc_rms=math.sqrt(s["acc2"][i] / c),
            body_acc_wk_rms=wk_rms,
            body_acc_vdv=float((s["wk4"][i] / self.fs) ** 0.25),
            comfort=comfort_band(wk_rms),
            body_acc_peak=float(self.peaks["acc"][i]),
            pitch_acc_rms=math.sqrt(s["pitch2"][i] / c),
            roll_acc_rms=math.sqrt(s["roll2"][i] / c),
            susp_defl_rms=corners(np.sqrt(s["ext2_4"][i] / c)),
            susp_travel_peak=corners(self.peaks["ext_4"][i]),
            tyre_defl_rms=corners(np.sqrt(s["tyre2_4"][i] / c)),
            tyre_load_rms=corners(load_rms),
            tyre_load_rel_rms=corners(load_rms / self.static[i]),
            force_rms=corners(np.sqrt(s["force2_4"][i] / c)),
            damper_power_mean=corners(s["power_4"][i] / c),
            tyre_off_road=corners(off),
            stop_contact=corners(stop),
            outside_linear_validity=bool(off.any() or stop.any()),
        )
