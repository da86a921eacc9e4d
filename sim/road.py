"""Road inputs under the four wheels.

A road is a profile per track (left, right) along the distance travelled;
at forward speed ``v`` the front wheels cross a point at time ``s / v`` and
the rear wheels ``(a + b) / v`` later (see docs: paper errata, item 6). Every
road answers :meth:`Road.heights`: road heights under the wheels at given
times, shape (N, 4), corner order FL RL FR RR.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from models.conventions import IS_FRONT, IS_LEFT
from models.params import VehicleParams

ISO8608_CLASSES: dict[str, float] = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}
"""ISO 8608 displacement PSD ``Gd(n0)`` at ``n0 = 0.1`` cycles/m, geometric
mean of each class, m^3 (i.e. m^2 per cycle/m)."""

ISO8608_N0 = 0.1
"""Reference spatial frequency, cycles/m."""
ISO8608_WAVINESS = 2.0
"""Exponent ``w`` of ``Gd(n) = Gd(n0) (n / n0)^-w``."""
ISO8608_BAND = (0.011, 2.83)
"""Spatial-frequency band of the standard, cycles/m (wavelengths 0.35 m to 90 m)."""


class Road(Protocol):
    """Anything that gives road heights under the four wheels."""

    def heights(self, t: np.ndarray) -> np.ndarray:
        """Road heights at times ``t`` (N,), s -> shape (N, 4), m, corner order."""


def wheel_delays(params: VehicleParams, speed: float) -> np.ndarray:
    """Time each wheel reaches a point the front axle crosses at t = 0, shape (4,), s."""
    return np.where(IS_FRONT, 0.0, params.rear_delay(speed))


def _per_wheel_times(t: np.ndarray, delays: np.ndarray) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))[:, None] - delays[None, :]


@dataclasses.dataclass(frozen=True)
class SineRoad:
    """The paper's road: ``q_front(t) = A sin(w t)`` from t = 0, rear delayed.

    Both tracks are alike (the paper's road excites no roll unless
    ``antisymmetric`` is set, which flips the right track: a roll check).

    Attributes:
        params: the vehicle (for the wheelbase).
        amplitude: m (paper: 0.02).
        omega: rad/s (paper: 13).
        speed: forward speed, m/s (paper: 20).
        antisymmetric: right track = minus left track.
    """

    params: VehicleParams
    amplitude: float = 0.02
    omega: float = 13.0
    speed: float = 20.0
    antisymmetric: bool = False

    def heights(self, t: np.ndarray) -> np.ndarray:
        """Road heights (N, 4), m; zero before the profile reaches a wheel."""
        tw = _per_wheel_times(t, wheel_delays(self.params, self.speed))
        h = np.where(tw >= 0.0, self.amplitude * np.sin(self.omega * tw), 0.0)
        if self.antisymmetric:
            h[:, ~np.asarray(IS_LEFT)] *= -1.0
        return h


@dataclasses.dataclass(frozen=True)
class BumpRoad:
    """A single cosine bump (``height > 0``) or pothole (``height < 0``) across both tracks.

    Profile along distance ``s`` from its start: ``height (1 - cos(2 pi s / length)) / 2``
    for ``0 <= s <= length``, flat elsewhere.

    Attributes:
        params: the vehicle.
        height: m (negative for a pothole).
        length: bump length along the road, m.
        speed: m/s.
        start: time the front wheels reach the bump, s.
    """

    params: VehicleParams
    height: float = 0.05
    length: float = 0.5
    speed: float = 10.0
    start: float = 0.5

    def heights(self, t: np.ndarray) -> np.ndarray:
        """Road heights (N, 4), m."""
        s = self.speed * (_per_wheel_times(t, wheel_delays(self.params, self.speed)) - self.start)
        inside = (s >= 0.0) & (s <= self.length)
        return np.where(
            inside, self.height * 0.5 * (1.0 - np.cos(2 * np.pi * s / self.length)), 0.0
        )


@dataclasses.dataclass(frozen=True)
class ProfileRoad:
    """Sampled left and right track profiles driven at constant speed.

    Attributes:
        params: the vehicle.
        left: left-track heights along distance, shape (S,), m.
        right: right-track heights, shape (S,), m.
        dx: sample spacing, m.
        speed: m/s.
    """

    params: VehicleParams
    left: np.ndarray
    right: np.ndarray
    dx: float
    speed: float

    def heights(self, t: np.ndarray) -> np.ndarray:
        """Road heights (N, 4), m, linearly interpolated; flat before the start and past the end."""
        s = self.speed * _per_wheel_times(t, wheel_delays(self.params, self.speed))
        grid = np.arange(self.left.size) * self.dx
        out = np.empty_like(s)
        for i, is_left in enumerate(IS_LEFT):
            track = self.left if is_left else self.right
            out[:, i] = np.interp(s[:, i], grid, track, left=0.0, right=track[-1])
        return out


def iso8608_psd(n: np.ndarray, road_class: str) -> np.ndarray:
    """ISO 8608 displacement PSD ``Gd(n)`` of a class, m^3.

    Args:
        n: spatial frequencies, cycles/m.
        road_class: ``"A"`` .. ``"H"``.

    Raises:
        ValueError: unknown class.
    """
    try:
        level = ISO8608_CLASSES[road_class]
    except KeyError:
        raise ValueError(
            f"unknown ISO 8608 road class {road_class!r} (known: {', '.join(ISO8608_CLASSES)})"
        ) from None
    return level * (np.asarray(n, dtype=float) / ISO8608_N0) ** (-ISO8608_WAVINESS)


def iso8608_profile(
    road_class: str,
    length: float,
    dx: float,
    seed: int | np.random.Generator,
    *,
    band: tuple[float, float] = ISO8608_BAND,
) -> np.ndarray:
    """A random road profile of an ISO 8608 class, by harmonic superposition.

    Each spatial-frequency bin ``n_k = k / L`` inside ``band`` gets a cosine
    of amplitude ``sqrt(2 Gd(n_k) / L)`` and a uniformly random phase, summed
    exactly with an inverse FFT; the one-sided PSD of the result equals
    ``Gd`` on the band.

    Args:
        road_class: ``"A"`` .. ``"H"``.
        length: profile length, m.
        dx: sample spacing, m (``1 / (2 dx)`` must exceed the band's top).
        seed: integer seed or a ``numpy.random.Generator``.
        band: spatial-frequency band, cycles/m.

    Returns:
        Heights along distance, shape (round(length / dx),), m, zero mean.

    Raises:
        ValueError: unknown class, a non-positive length or spacing, or a
            spacing whose Nyquist frequency is inside the band.
    """
    if not (length > 0 and dx > 0):
        raise ValueError(f"road length and dx must be positive, got {length} and {dx}")
    if 0.5 / dx <= band[1]:
        raise ValueError(
            f"road spacing dx = {dx} m is too coarse for the band up to {band[1]} cycles/m: "
            f"use dx < {0.5 / band[1]:.4f} m"
        )
    rng = np.random.default_rng(seed)
    n_samples = round(length / dx)
    freqs = np.fft.rfftfreq(n_samples, d=dx)
    span = n_samples * dx
    in_band = (freqs >= band[0]) & (freqs <= band[1]) & (freqs > 0)
    amplitude = np.zeros(freqs.size)
    amplitude[in_band] = np.sqrt(2.0 * iso8608_psd(freqs[in_band], road_class) / span)
    phase = rng.uniform(0.0, 2 * np.pi, freqs.size)
    spectrum = 0.5 * n_samples * amplitude * np.exp(1j * phase)
    return np.fft.irfft(spectrum, n=n_samples)


def iso8608_road(
    params: VehicleParams,
    road_class: str,
    *,
    speed: float,
    duration: float,
    seed: int,
    dx: float = 0.05,
    correlation: float = 0.0,
) -> ProfileRoad:
    """A random ISO 8608 road long enough for ``duration`` at ``speed``.

    Args:
        params: the vehicle.
        road_class: ``"A"`` .. ``"H"``.
        speed: m/s.
        duration: s.
        seed: seeds both tracks (the same seed gives the same road, bit for bit).
        dx: sample spacing, m.
        correlation: left/right correlation in [0, 1]: 0 independent tracks,
            1 identical (frequency-independent coherence).

    Raises:
        ValueError: a correlation outside [0, 1], or as :func:`iso8608_profile`.
    """
    if not 0.0 <= correlation <= 1.0:
        raise ValueError(f"road correlation must be in [0, 1], got {correlation}")
    rng = np.random.default_rng(seed)
    length = speed * duration + params.wheelbase + 10.0
    left = iso8608_profile(road_class, length, dx, rng)
    other = iso8608_profile(road_class, length, dx, rng)
    right = correlation * left + np.sqrt(1.0 - correlation**2) * other
    # Fade in over the first 5 m so the car starts on level ground at rest.
    ramp = np.clip(np.arange(left.size) * dx / 5.0, 0.0, 1.0)
    return ProfileRoad(params, left * ramp, right * ramp, dx, speed)
