"""Road inputs under the four wheels.

A road is a profile per track (left, right) along the distance travelled;
at forward speed ``v`` the front wheels cross a point at time ``s / v`` and
the rear wheels ``(a + b) / v`` later (``docs/paper.md``, erratum 6). Every
road answers :meth:`Road.heights`: road heights under the wheels at given
times, shape (N, 4), corner order FL RL FR RR.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Literal, Protocol

import numpy as np
import pydantic

from models.conventions import IS_FRONT, IS_LEFT
from models.errors import UserError
from models.params import VehicleParams
from models.schema import Schema, number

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
    """Anything that gives road heights under the four wheels.

    The project's roads also carry ``speed`` (m/s), the forward speed the
    trajectory records for rendering; a road without it renders refused.
    """

    def heights(self, t: np.ndarray) -> np.ndarray:
        """Road heights at times ``t`` (N,), s -> shape (N, 4), m, corner order."""


def wheel_delays(params: VehicleParams, speed: float) -> np.ndarray:
    """Time each wheel reaches a point the front axle crosses at t = 0, shape (4,), s."""
    return np.where(IS_FRONT, 0.0, params.rear_delay(speed))


def _per_wheel_times(t: np.ndarray, delays: np.ndarray) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))[:, None] - delays[None, :]


MAX_SPEED = 100.0
"""The fastest a road is driven, m/s (360 km/h: past any road car's top speed; speeds
are m/s everywhere, so a speed in km/h above it is caught, though 72 for 72 km/h is
not)."""

MAX_FEATURE = 10.0
"""The largest sine amplitude, bump height or pothole depth, m (a 5 m bump is a test of
the tyre far past the stops; more is a slip of units). A gentle hill of any height
up to it runs: the runaway check measures the body and the wheels from the road
under them (:func:`sim.runner.road_relative`), so only a feature the car cannot
follow (travel, tyre or attitude past the limits) ends as a divergence."""

MIN_DX = 1e-3
"""The finest ISO 8608 sample spacing, m (1 mm: below the tyre's contact patch)."""

MAX_ROAD_SAMPLES = 20_000_000
"""The most samples an ISO 8608 track may have (160 MB of float64 per track; 1000 km
at the default 5 cm spacing)."""


class SineRoadSpec(Schema):
    """A scenario's ``[road] type = "sine"``: the paper's road (:class:`SineRoad`)."""

    schema_name = "road"
    type: Literal["sine"] = "sine"
    amplitude: float = number(0.02, unit="m", ge=0.0, le=MAX_FEATURE)
    omega: float = number(13.0, unit="rad/s", gt=0.0)
    speed: float = number(20.0, unit="m/s", gt=0.0, le=MAX_SPEED)
    antisymmetric: bool = pydantic.Field(False, strict=True)

    def build(self, params: VehicleParams, *, duration: float) -> Road:
        """The road for ``params`` (``duration`` unused: the sine never ends)."""
        return SineRoad(params, self.amplitude, self.omega, self.speed, self.antisymmetric)

    def check(self, params: VehicleParams, *, duration: float, timestep: float) -> None:
        """Refuse a sine the timestep aliases (at or above its Nyquist frequency)."""
        del params, duration
        if self.omega * timestep >= np.pi:
            raise UserError(
                f"[road] omega {self.omega:g} rad/s is at or above the timestep's Nyquist "
                f"frequency pi/timestep = {np.pi / timestep:.4g} rad/s: the car would "
                "see an aliased road"
            )


class _OneEventSpec(Schema):
    """What a bump and a pothole share: the event's length, the speed and when it starts."""

    schema_name = "road"
    type: str  # each subclass's tag (declared here so that it comes first, as in a file)
    length: float = number(0.5, unit="m", gt=0.0)
    speed: float = number(10.0, unit="m/s", gt=0.0, le=MAX_SPEED)
    start: float = number(0.5, unit="s", ge=0.0)

    def check(self, params: VehicleParams, *, duration: float, timestep: float) -> None:
        """Refuse an event that reaches the car only after the run ends."""
        del params, timestep
        if self.start >= duration:
            raise UserError(
                f"[road] start {self.start:g} s: the {self.type} reaches the front wheels "
                f"after the run ends (duration {duration:g} s)"
            )


class BumpRoadSpec(_OneEventSpec):
    """``[road] type = "bump"``: one cosine bump (:class:`BumpRoad`)."""

    type: Literal["bump"] = "bump"
    height: float = number(0.05, unit="m", gt=0.0, le=MAX_FEATURE)

    def build(self, params: VehicleParams, *, duration: float) -> Road:
        """The road for ``params``."""
        return BumpRoad(params, self.height, self.length, self.speed, self.start)


class PotholeRoadSpec(_OneEventSpec):
    """``[road] type = "pothole"``: a bump of height ``-depth``."""

    type: Literal["pothole"] = "pothole"
    depth: float = number(0.05, unit="m", gt=0.0, le=MAX_FEATURE)

    def build(self, params: VehicleParams, *, duration: float) -> Road:
        """The road for ``params``."""
        return BumpRoad(params, -self.depth, self.length, self.speed, self.start)


def _class_name(value: Any) -> Any:
    if isinstance(value, str) and value not in ISO8608_CLASSES:
        raise ValueError(f"must be one of {', '.join(ISO8608_CLASSES)}")
    return value


class ISO8608RoadSpec(Schema):
    """``[road] type = "iso8608"``: a random road of an ISO 8608 class (:func:`iso8608_road`)."""

    schema_name = "road"
    type: Literal["iso8608"] = "iso8608"
    road_class: Annotated[
        str, pydantic.Field(strict=True), pydantic.AfterValidator(_class_name)
    ] = "C"
    speed: float = number(20.0, unit="m/s", gt=0.0, le=MAX_SPEED)
    seed: int = pydantic.Field(0, strict=True, ge=0)
    correlation: float = number(0.0, unit="-", ge=0.0, le=1.0)
    dx: float = number(0.05, unit="m", ge=MIN_DX, lt=0.5 / ISO8608_BAND[1])

    def check(self, params: VehicleParams, *, duration: float, timestep: float) -> None:
        """Refuse a road too long to draw (:func:`iso8608_lengths`)."""
        del timestep
        iso8608_lengths(params, speed=self.speed, duration=duration, dx=self.dx)

    def build(self, params: VehicleParams, *, duration: float) -> Road:
        """A profile long enough for ``duration`` at the spec's speed."""
        return iso8608_road(
            params, self.road_class, speed=self.speed, duration=duration, seed=self.seed,
            dx=self.dx, correlation=self.correlation,
        )  # fmt: skip


RoadSpec = Annotated[
    SineRoadSpec | BumpRoadSpec | PotholeRoadSpec | ISO8608RoadSpec,
    pydantic.Field(discriminator="type"),
]
"""A scenario's ``[road]`` table: a union tagged by ``type``."""
ROAD_TYPES: tuple[str, ...] = ("sine", "bump", "pothole", "iso8608")

_ROAD_ADAPTER = pydantic.TypeAdapter(RoadSpec)


def road_spec(
    data: Any, *, source: str
) -> SineRoadSpec | BumpRoadSpec | PotholeRoadSpec | ISO8608RoadSpec:
    """Validate a ``[road]`` table (``type`` defaults to ``"sine"``) into its spec.

    Raises:
        UserError: one line naming ``source``, the key and the problem.
    """
    from models.schema import one_line, validate_with

    if isinstance(data, Schema):
        return data
    if not isinstance(data, dict) and not hasattr(data, "keys"):
        raise UserError(f"{source}: [road]: must be a table, got {data!r}")
    data = dict(data)
    data.setdefault("type", "sine")
    if data["type"] not in ROAD_TYPES:
        raise UserError(
            f"{source}: [road] type: must be one of {', '.join(ROAD_TYPES)}, got {data['type']!r}"
        )
    try:
        return validate_with(_ROAD_ADAPTER, data)
    except pydantic.ValidationError as exc:
        line = one_line(exc, source=source, prefix=("road",))
        # the tag is part of pydantic's path ("[road.sine] amplitude"): drop it
        raise UserError(
            line.replace(f"[road.{data['type']}] ", "[road] ").replace(
                f"[road.{data['type']}.", "[road."
            )
        ) from None


def _default(spec: type[Schema], name: str) -> Any:
    """A road field's default, read from its spec: defaults are written once."""
    return spec.model_fields[name].default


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
    amplitude: float = _default(SineRoadSpec, "amplitude")
    omega: float = _default(SineRoadSpec, "omega")
    speed: float = _default(SineRoadSpec, "speed")
    antisymmetric: bool = _default(SineRoadSpec, "antisymmetric")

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
    height: float = _default(BumpRoadSpec, "height")
    length: float = _default(BumpRoadSpec, "length")
    speed: float = _default(BumpRoadSpec, "speed")
    start: float = _default(BumpRoadSpec, "start")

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
        raise UserError(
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
    exactly with an inverse FFT; the one-sided PSD of the samples equals
    ``Gd`` on the band. (:class:`ProfileRoad` interpolates them linearly,
    which passes ``sinc^4(n dx)`` of it: 0.90 at 2.5 cycles/m with the default
    ``dx`` of 0.05 m, 40-56 Hz at 20 m/s, far above wheel hop.)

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
        raise UserError(f"road length and dx must be positive, got {length} and {dx}")
    if 0.5 / dx <= band[1]:
        raise UserError(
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


ISO8608_LENGTH = 2000.0
"""Length every ISO 8608 road is drawn at (at least), m; a run keeps what it drives.

So a seed is one road, bit for bit, whatever the run's speed and duration (up
to 100 s at 20 m/s: a run that needs more draws a longer road of its own), and
a short run keeps the band's longest waves (90 m): drawn at its own length, a
2 s run at 10 m/s had 0.77 of the class's RMS and seed 0's first 200 m at 10
and 20 s correlated at -0.17."""


def iso8608_lengths(
    params: VehicleParams, *, speed: float, duration: float, dx: float
) -> tuple[float, float]:
    """The length a run drives on an ISO 8608 road and the length it is drawn at, m.

    Raises:
        UserError: the drawn road would be more than :data:`MAX_ROAD_SAMPLES` per track.
    """
    needed = speed * duration + params.wheelbase + 10.0
    drawn = max(ISO8608_LENGTH, needed)  # the same road for every run that fits in it
    if drawn / dx > MAX_ROAD_SAMPLES:
        raise UserError(
            f"[road] an ISO 8608 road of {drawn:.4g} m at dx = {dx:g} m is {drawn / dx:.3g} "
            f"samples per track; the limit is {MAX_ROAD_SAMPLES:,} (a shorter run, or a "
            "coarser dx)"
        )
    return needed, drawn


def iso8608_road(
    params: VehicleParams,
    road_class: str,
    *,
    speed: float,
    duration: float,
    seed: int,
    dx: float = _default(ISO8608RoadSpec, "dx"),
    correlation: float = _default(ISO8608RoadSpec, "correlation"),
) -> ProfileRoad:
    """A random ISO 8608 road long enough for ``duration`` at ``speed``.

    Args:
        params: the vehicle.
        road_class: ``"A"`` .. ``"H"``.
        speed: m/s.
        duration: s.
        seed: seeds both tracks: the same seed gives the same road, bit for bit, at
            any speed and duration that fit in :data:`ISO8608_LENGTH`.
        dx: sample spacing, m.
        correlation: left/right correlation in [0, 1]: 0 independent tracks,
            1 identical (frequency-independent coherence).

    Raises:
        ValueError: a correlation outside [0, 1], or as :func:`iso8608_profile`.
    """
    if not 0.0 <= correlation <= 1.0:
        raise UserError(f"road correlation must be in [0, 1], got {correlation}")
    rng = np.random.default_rng(seed)
    needed, drawn = iso8608_lengths(params, speed=speed, duration=duration, dx=dx)
    keep = round(needed / dx)
    left = iso8608_profile(road_class, drawn, dx, rng)[:keep]
    other = iso8608_profile(road_class, drawn, dx, rng)[:keep]
    right = correlation * left + np.sqrt(1.0 - correlation**2) * other
    # Fade in over the first 5 m so the car starts on level ground at rest.
    ramp = np.clip(np.arange(left.size) * dx / 5.0, 0.0, 1.0)
    return ProfileRoad(params, left * ramp, right * ramp, dx, speed)


@dataclasses.dataclass(frozen=True, eq=False)
class RoadSamples:
    """A road sampled once for a run of ``n`` steps of ``dt``: what the plants read.

    Attributes:
        ends: heights at the step boundaries ``k dt``, shape (n + 1, 4), m
            (the linear plant integrates a road linear between them).
        mid: heights at the step midpoints ``(k + 1/2) dt``, shape (n, 4), m
            (the MuJoCo plant holds the road at them over a step).
    """

    ends: np.ndarray
    mid: np.ndarray

    @classmethod
    def of(cls, road: Road, times: np.ndarray) -> RoadSamples:
        """Sample ``road`` at ``times`` (shape (n + 1,), uniform) and at the midpoints.

        Raises:
            UserError: a height that is NaN or infinite (the time is named).
        """
        dt = float(times[1] - times[0])
        ends = road.heights(times)
        mid = road.heights(times[:-1] + dt / 2)
        error = nonfinite_heights(ends, mid, times)
        if error is not None:
            raise error
        return cls(ends, mid)


def nonfinite_heights(ends: np.ndarray, mid: np.ndarray, times: np.ndarray) -> UserError | None:
    """The error naming the first time a road height is NaN or infinite, or None.

    Args:
        ends: heights at ``times``, (n + 1, 4), m.
        mid: heights at the midpoints after ``times[:-1]``, (n, 4), m.
        times: (n + 1,), s.
    """
    for heights in (ends, mid):
        bad = ~np.isfinite(heights).all(axis=1)
        if bad.any():
            t_bad = times[int(np.argmax(bad))]
            return UserError(f"road height is not finite (NaN or infinite) at t = {t_bad:.3f} s")
    return None
