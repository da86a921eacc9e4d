"""The paper's fuzzy controller (section 3, Table 1, eq. 3).

See ``docs/paper.md`` (the errata) and ``docs/controllers.md``.

Three layers, slowest and most obvious first:

* :data:`PAPER_RULES` -- Table 1 as a mapping ``{(e_label, ec_label): u_label}``.
* :class:`MamdaniFIS` -- the exact reference: seven triangular terms per
  normalised universe ``[-1, 1]``, AND = min, implication = min (clipping),
  aggregation = max, centroid defuzzification computed *analytically* (the
  aggregated output membership is piecewise linear, so its area and first
  moment are sums of exact segment integrals). Vectorised over any number of
  input points. Tested against scikit-fuzzy's ``ControlSystem``.
* :class:`FuzzySurface` -- the compiled hot path: the same surface sampled on a
  fine grid whose lines include every term centre and mid-point (``n - 1``
  divisible by 12), read back by linear interpolation on triangles split
  along the surface's known kinks. Tested against :class:`MamdaniFIS`.

:class:`FuzzyController` scales physical inputs by eq. (3)
(``E = e / k_e``, ``EC = ec / k_ec``, ``u = k_u U``), saturates them at the
domain, and evaluates the surface for the four corners (FL, RL, FR, RR) in
plain Python floats: for four points, scalar arithmetic is about ten times
faster than :meth:`FuzzySurface.evaluate`'s chain of tiny numpy operations
(8 us against 90 us per call on the development machine).

Sign convention (``docs/paper.md``): ``e`` is the suspension extension
``z_body - x_wheel`` (m), ``ec`` its rate (m/s), and ``u`` > 0 pushes the body
up and the wheel down.
"""

from __future__ import annotations

import array
import functools
import hashlib
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any, ClassVar

import numpy as np
import pydantic

from controllers.base import CornerOption, Observation
from models.conventions import IS_FRONT, N_CORNERS
from models.errors import UserError
from models.schema import Schema

LABELS: tuple[str, ...] = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
"""The seven linguistic terms, most negative first (index = term number)."""
N_TERMS = len(LABELS)
TERM_CENTRES: np.ndarray = np.linspace(-1.0, 1.0, N_TERMS)
"""Centres of the triangular terms on every normalised universe, shape (7,)."""
TERM_HALF_WIDTH = 2.0 / (N_TERMS - 1)  # 1/3: neighbouring triangles cross at 0.5

# Table 1 exactly as printed: columns E = PB PM PS ZE NS NM NB (left to right),
# rows EC = NB NM NS ZE PS PM PB (top to bottom).
_TABLE1_E_COLUMNS = ("PB", "PM", "PS", "ZE", "NS", "NM", "NB")
_TABLE1_EC_ROWS = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
_TABLE1 = (
    "PM PS ZE NS NS NS NM",  # EC = NB
    "PM PM PS NS NM NM NM",  # EC = NM
    "PB PB PM NS NM NM NB",  # EC = NS
    "PB PB PM ZE NM NB NB",  # EC = ZE
    "PB PM PM PS NM NB NB",  # EC = PS
    "PM PM PM PS NS NM NM",  # EC = PM
    "PM PS PS PS ZE NS NM",  # EC = PB
)


def _parse_table1() -> dict[tuple[str, str], str]:
    rules: dict[tuple[str, str], str] = {}
    for ec_label, row in zip(_TABLE1_EC_ROWS, _TABLE1, strict=True):
        for e_label, u_label in zip(_TABLE1_E_COLUMNS, row.split(), strict=True):
            rules[(e_label, ec_label)] = u_label
    return rules


PAPER_RULES: Mapping[tuple[str, str], str] = MappingProxyType(_parse_table1())
"""Table 1 of the paper: ``{(e_label, ec_label): u_label}``, 49 entries."""

FRONT_DOMAIN: tuple[float, float, float] = (0.04, 0.5, 300.0)
"""Front dampers' scale factors ``(k_e m, k_ec m/s, k_u N)`` (``docs/paper.md``, erratum 7)."""
REAR_DOMAIN: tuple[float, float, float] = (0.04, 1.0, 400.0)
"""Rear dampers' scale factors ``(k_e m, k_ec m/s, k_u N)`` (``docs/paper.md``, erratum 7)."""


def membership(x: np.ndarray) -> np.ndarray:
    """Memberships of normalised values in the seven triangular terms.

    Args:
        x: normalised values, any shape ``S``; values outside ``[-1, 1]`` are
            saturated first (the end terms then read 1).

    Returns:
        Array of shape ``S + (7,)``, term order :data:`LABELS`.
    """
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    return np.maximum(0.0, 1.0 - np.abs(x[..., None] - TERM_CENTRES) / TERM_HALF_WIDTH)


def rule_matrix(rules: Mapping[tuple[str, str], str]) -> np.ndarray:
    """Rules as an index matrix ``R[i_e, i_ec] = i_u`` (term numbers, :data:`LABELS`).

    Raises:
        ValueError: a missing or extra entry, or an unknown label (named).
    """
    index = {label: i for i, label in enumerate(LABELS)}
    expected = {(a, b) for a in LABELS for b in LABELS}
    missing = expected - set(rules)
    if missing:
        raise ValueError(f"rule table lacks {len(missing)} entries, e.g. {sorted(missing)[0]}")
    extra = set(rules) - expected
    if extra:
        raise ValueError(f"rule table has unknown antecedents, e.g. {sorted(extra)[0]}")
    table = np.empty((N_TERMS, N_TERMS), dtype=np.intp)
    for (e_label, ec_label), u_label in rules.items():
        if u_label not in index:
            raise ValueError(
                f"rule ({e_label}, {ec_label}) -> {u_label!r}: unknown label "
                f"(known: {', '.join(LABELS)})"
            )
        table[index[e_label], index[ec_label]] = index[u_label]
    return table


def _segment_integrals(
    t0: np.ndarray, t1: np.ndarray, f0: np.ndarray, f1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``int f dt`` and ``int t f dt`` of a linear ``f`` over ``[t0, t1]``."""
    w = t1 - t0
    area = 0.5 * w * (f0 + f1)
    moment = w / 6.0 * (t0 * (2.0 * f0 + f1) + t1 * (f0 + 2.0 * f1))
    return area, moment


def centroid_exact(w: np.ndarray) -> np.ndarray:
    """Exact centroid of the max-min aggregated output on ``[-1, 1]``.

    Between neighbouring centres ``c_j`` and ``c_j+1`` only terms ``j`` and
    ``j+1`` are non-zero, so with ``t = (u - c_j) / h`` the aggregated membership
    is ``max(min(w_j, 1 - t), min(w_j+1, t))``: piecewise linear with kinks only
    at ``t`` in ``{1 - w_j, w_j+1, 1/2, w_j, 1 - w_j+1}``. Sorting those
    candidates and integrating each linear piece exactly gives the area and
    moment with no discretisation error.

    Args:
        w: firing strength of each output term, shape ``(N, 7)``, in ``[0, 1]``.

    Returns:
        Centroids, shape ``(N,)``; 0 where nothing fires.
    """
    a = w[:, :-1, None]  # (N, 6, 1) left term of each interval
    b = w[:, 1:, None]  # right term
    n = w.shape[0]
    cand = np.concatenate(
        (
            np.zeros((n, N_TERMS - 1, 1)),
            np.ones((n, N_TERMS - 1, 1)),
            np.full((n, N_TERMS - 1, 1), 0.5),
            1.0 - a,
            b,
            a,
            1.0 - b,
        ),
        axis=2,
    )
    cand = np.sort(np.clip(cand, 0.0, 1.0), axis=2)  # (N, 6, 7)
    f = np.maximum(np.minimum(a, 1.0 - cand), np.minimum(b, cand))
    area_t, moment_t = _segment_integrals(cand[..., :-1], cand[..., 1:], f[..., :-1], f[..., 1:])
    area_t = area_t.sum(axis=2)  # (N, 6), in units of t
    moment_t = moment_t.sum(axis=2)
    h = TERM_HALF_WIDTH
    area = h * area_t
    moment = TERM_CENTRES[:-1] * area + h * h * moment_t
    total = area.sum(axis=1)
    return np.divide(moment.sum(axis=1), total, out=np.zeros(n), where=total > 0.0)


def centroid_sampled(w: np.ndarray, universe: np.ndarray) -> np.ndarray:
    """Centroid of the aggregated output sampled on ``universe`` (the slow, obvious way).

    The membership is evaluated at the samples and the piecewise-linear
    interpolant integrated (what scikit-fuzzy does). Converges to
    :func:`centroid_exact` as the grid is refined.

    Args:
        w: firing strengths, shape ``(N, 7)``.
        universe: increasing sample points spanning ``[-1, 1]``, shape ``(M,)``.

    Returns:
        Centroids, shape ``(N,)``.
    """
    terms = membership(universe)  # (M, 7)
    agg = np.max(np.minimum(w[:, None, :], terms[None, :, :]), axis=2)  # (N, M)
    area, moment = _segment_integrals(universe[:-1], universe[1:], agg[:, :-1], agg[:, 1:])
    area = area.sum(axis=1)
    return np.divide(moment.sum(axis=1), area, out=np.zeros(len(w)), where=area > 0.0)


class MamdaniFIS:
    """Exact two-input Mamdani max-min inference with centroid defuzzification.

    The reference implementation: obvious, vectorised, exact (see
    :func:`centroid_exact`). Seven triangular terms on each normalised
    universe ``[-1, 1]`` (centres ``-1, -2/3, ..., 1``, half-width 1/3); inputs
    outside ``[-1, 1]`` saturate.

    Args:
        rules: ``{(e_label, ec_label): u_label}`` with all 49 antecedent pairs.
        universe: optional output sample points; by default the centroid is
            exact, otherwise it is computed on these samples like scikit-fuzzy.

    Raises:
        ValueError: an incomplete or malformed rule table.
    """

    def __init__(
        self,
        rules: Mapping[tuple[str, str], str] = PAPER_RULES,
        *,
        universe: np.ndarray | None = None,
    ) -> None:
        self.rules = MappingProxyType(dict(rules))
        self.table = rule_matrix(rules)
        self.universe = None if universe is None else np.asarray(universe, dtype=float)
        # one (49,) mask per output term: which (e, ec) pairs conclude it
        flat = self.table.ravel()
        self._masks = [flat == k for k in range(N_TERMS)]

    def firing(self, E: np.ndarray, EC: np.ndarray) -> np.ndarray:
        """Firing strength of each output term (max over its rules of min(mu_E, mu_EC)).

        Args:
            E: normalised extension, shape (N,).
            EC: normalised extension rate, shape (N,).

        Returns:
            Array of shape (N, 7).
        """
        mu_e = membership(E)
        mu_ec = membership(EC)
        strength = np.minimum(mu_e[:, :, None], mu_ec[:, None, :]).reshape(len(mu_e), -1)
        w = np.zeros((len(mu_e), N_TERMS))
        for k, mask in enumerate(self._masks):
            if mask.any():
                w[:, k] = strength[:, mask].max(axis=1)
        return w

    def evaluate(self, E: np.ndarray | float, EC: np.ndarray | float) -> np.ndarray:
        """Normalised output ``U`` in ``[-1, 1]`` at the given normalised inputs.

        Args:
            E: normalised extension ``e / k_e``, any shape (broadcast with ``EC``).
            EC: normalised rate ``ec / k_ec``.

        Returns:
            ``U``, the broadcast shape of the inputs (a 0-d array for scalars).
        """
        E, EC = np.broadcast_arrays(np.asarray(E, dtype=float), np.asarray(EC, dtype=float))
        shape = E.shape
        e_flat, ec_flat = E.ravel(), EC.ravel()
        out = np.empty(e_flat.size)
        chunk = 20_000  # bounds the (chunk, 6, 7) temporaries to a few MB
        for start in range(0, e_flat.size, chunk):
            sl = slice(start, start + chunk)
            w = self.firing(e_flat[sl], ec_flat[sl])
            if self.universe is None:
                out[sl] = centroid_exact(w)
            else:
                out[sl] = centroid_sampled(w, self.universe)
        return out.reshape(shape)


TABLE_CACHE_ENV = "MR_SUSPENSION_CACHE"
"""Folder of the cached fuzzy tables (default ``~/.cache/mr-suspension``; empty: no cache)."""
_TABLE_VERSION = "fuzzy-table-1"  # bump when the table's arithmetic changes


def build_table(rules: Mapping[tuple[str, str], str], n: int) -> np.ndarray:
    """The surface on an ``n`` x ``n`` grid of ``[-1, 1]^2``, computed (about 1 s at n = 601).

    Returns:
        ``U[i, j]`` at ``(E, EC) = (grid[i], grid[j])``, shape (n, n).
    """
    grid = np.linspace(-1.0, 1.0, n)
    return MamdaniFIS(rules).evaluate(grid[:, None], grid[None, :])


def _table_key(rules_key: tuple, n: int) -> str:
    """The checksum naming a table: the rules, the size and the algorithm's version."""
    return hashlib.sha256(repr((_TABLE_VERSION, rules_key, n)).encode()).hexdigest()[:24]


def _cache_dir() -> Path | None:
    folder = os.environ.get(TABLE_CACHE_ENV)
    if folder is None:
        return Path.home() / ".cache" / "mr-suspension"
    return Path(folder) if folder else None


def cached_table(rules: Mapping[tuple[str, str], str], n: int) -> np.ndarray:
    """:func:`build_table`, read from the cache when a file for these rules exists.

    The file is named by a checksum of Table 1 (the rules), ``n`` and the
    algorithm's version, and holds the table's own SHA-256: a file that is
    missing, truncated, or fails either check is rebuilt and rewritten
    (atomically: a temporary file, then a rename). An unwritable cache folder
    only costs the build.
    """
    rules_key = tuple(sorted(rules.items()))
    folder = _cache_dir()
    if folder is None:
        return build_table(rules, n)
    path = folder / f"fuzzy-{_table_key(rules_key, n)}.npz"
    try:
        with np.load(path, allow_pickle=False) as data:
            table, digest = data["table"], str(data["sha256"])
        if table.shape == (n, n) and hashlib.sha256(table.tobytes()).hexdigest() == digest:
            return table
    except (OSError, KeyError, ValueError, EOFError):
        pass  # absent or unreadable: rebuild
    table = build_table(rules, n)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, suffix=".tmp", delete=False) as f:
            np.savez(f, table=table, sha256=hashlib.sha256(table.tobytes()).hexdigest())
        os.replace(f.name, path)
    except OSError:
        pass  # a read-only home: no cache, same table
    return table


@functools.lru_cache(maxsize=8)
def _compiled_table(
    rules_key: tuple[tuple[tuple[str, str], str], ...], n: int
) -> tuple[np.ndarray, np.ndarray, array.array, bytes]:
    """Table, triangulation flags and their hot-path copies, built once per process."""
    table = cached_table(dict(rules_key), n)
    table.setflags(write=False)
    m = (n - 1) // (N_TERMS - 1)  # sub-cells per input cell
    idx = np.arange(n) % m
    anti = (idx[:, None] + idx[None, :]) == m - 1  # split along the anti-diagonal
    anti.setflags(write=False)
    # Compact buffers for the scalar hot path: indexing yields Python floats / ints,
    # and a contiguous array of doubles stays in cache far better than a list of
    # 361 201 float objects.
    return table, anti, array.array("d", table.ravel()), bytes(anti.ravel().astype(np.uint8))


class FuzzySurface:
    """The fuzzy surface compiled into a lookup table with kink-aligned linear interpolation.

    The grid has ``n`` nodes per axis on ``[-1, 1]`` with ``n - 1 = 6 m``, ``m``
    even. The exact surface is smooth except along known lines: the term
    centres (multiples of 1/3), the mid-lines between them (where two rules'
    strengths swap), and the two diagonals of every 1/3 x 1/3 input cell
    (where ``mu_E`` equals ``mu_EC``). With this grid the first two families
    are grid lines and the diagonals run corner to corner through sub-cells,
    so each sub-cell is split into two triangles along the diagonal the kink
    follows (the anti-diagonal on a cell's anti-diagonal, the main diagonal
    elsewhere) and interpolated linearly on each. The error is then second
    order in the grid step, not first order as with bilinear interpolation
    across a kink: about 4e-4 of the output half-range at ``n = 601``
    (``tests/test_fuzzy.py``).

    Args:
        rules: the rule table (default Table 1).
        n: nodes per axis (default 601: a 2.9 MB table, about 1 s to build,
            cached per process).

    Raises:
        ValueError: ``n - 1`` not a positive multiple of 12.
    """

    def __init__(self, rules: Mapping[tuple[str, str], str] = PAPER_RULES, *, n: int = 601) -> None:
        step = 2 * (N_TERMS - 1)
        if n < step + 1 or (n - 1) % step != 0:
            raise ValueError(f"table size n={n}: n - 1 must be a positive multiple of {step}")
        self.n = n
        self.table, self.anti, self.flat, self.flat_anti = _compiled_table(
            tuple(sorted(rules.items())), n
        )
        self.scale = 0.5 * (n - 1)  # grid index per normalised unit

    def evaluate(self, E: np.ndarray | float, EC: np.ndarray | float) -> np.ndarray:
        """Vectorised lookup (any broadcastable shapes), same arithmetic as the hot path.

        Args:
            E: normalised extension; saturated to [-1, 1].
            EC: normalised rate; saturated to [-1, 1].

        Returns:
            ``U``, the broadcast shape.
        """
        E, EC = np.broadcast_arrays(np.asarray(E, dtype=float), np.asarray(EC, dtype=float))
        last = self.n - 2
        x = (np.clip(E, -1.0, 1.0) + 1.0) * self.scale
        y = (np.clip(EC, -1.0, 1.0) + 1.0) * self.scale
        i = np.minimum(x.astype(np.intp), last)
        j = np.minimum(y.astype(np.intp), last)
        fx = x - i
        fy = y - j
        t = self.table
        f00 = t[i, j]
        f01 = t[i, j + 1]
        f10 = t[i + 1, j]
        f11 = t[i + 1, j + 1]
        main = np.where(
            fx >= fy,
            f00 + (f10 - f00) * fx + (f11 - f10) * fy,
            f00 + (f01 - f00) * fy + (f11 - f01) * fx,
        )
        anti = np.where(
            fx + fy <= 1.0,
            f00 + (f10 - f00) * fx + (f01 - f00) * fy,
            f11 + (f01 - f11) * (1.0 - fx) + (f10 - f11) * (1.0 - fy),
        )
        return np.where(self.anti[i, j], anti, main)


def _positive_corners(value: Any) -> Any:
    if value is not None and any(v == 0.0 for v in value):
        raise ValueError("must be positive")
    return value


class FuzzyOptions(Schema):
    """``[controller] name = "fuzzy"`` options: the three scale factors (all or none)
    and the lookup-table size."""

    schema_name: ClassVar[str] = "fuzzy options"
    ke: Annotated[CornerOption, pydantic.AfterValidator(_positive_corners)] = None
    kec: Annotated[CornerOption, pydantic.AfterValidator(_positive_corners)] = None
    ku: CornerOption = None
    table_size: int = pydantic.Field(601, strict=True, ge=13, le=10_001)

    @pydantic.model_validator(mode="after")
    def _all_or_none(self) -> FuzzyOptions:
        given = [k for k in ("ke", "kec", "ku") if getattr(self, k) is not None]
        if given and len(given) != 3:
            raise ValueError("give all of ke, kec, ku or none (the paper's domains)")
        return self


class FuzzyController:
    """Four Mamdani controllers, one per damper (paper section 3).

    ``command(obs)`` is ``force(obs.ext, obs.ext_rate)``: desired damper forces
    from the suspension extensions and their rates, each corner with its own
    scale factors (eq. 3). Inputs beyond their domains saturate.

    Args:
        ke: extension scale factors per corner, shape (4,), m.
        kec: extension-rate scale factors per corner, shape (4,), m/s.
        ku: force scale factors per corner, shape (4,), N.
        rules: rule table (default :data:`PAPER_RULES`).
        table_size: lookup-table nodes per axis (``n - 1`` a multiple of 12).
    """

    name = "fuzzy"
    ignores_damper: ClassVar[bool] = False
    Options: ClassVar[type[Schema]] = FuzzyOptions
    adds_to_passive: ClassVar[bool] = True  # its force adds to the passive damper (models.damper)

    def __init__(
        self,
        ke: np.ndarray,
        kec: np.ndarray,
        ku: np.ndarray,
        *,
        rules: Mapping[tuple[str, str], str] = PAPER_RULES,
        table_size: int = 601,
    ) -> None:
        self.ke = _corner_vector(ke, "ke")
        self.kec = _corner_vector(kec, "kec")
        self.ku = _corner_vector(ku, "ku", allow_zero=True)
        self.surface = FuzzySurface(rules, n=table_size)
        self.fis = MamdaniFIS(rules)
        s = self.surface.scale
        # grid coordinate x = (e / ke + 1) * s = e * gx + s; saturation in grid units
        self._corners = tuple(
            (float(s / ke_i), float(s / kec_i), float(ku_i))
            for ke_i, kec_i, ku_i in zip(self.ke, self.kec, self.ku, strict=True)
        )
        # The same factors as arrays for :meth:`force_stacked` (a batch stacks them to (N, 4)).
        self._gx, self._gy, self._ku = s / self.ke, s / self.kec, self.ku.copy()

    @classmethod
    def paper(cls, *, table_size: int = 601) -> FuzzyController:
        """The paper's controllers: front and rear domains of ``docs/paper.md``, erratum 7."""
        dom = np.array([FRONT_DOMAIN if front else REAR_DOMAIN for front in IS_FRONT])
        return cls(dom[:, 0], dom[:, 1], dom[:, 2], table_size=table_size)

    def reset(self) -> None:
        """No internal state."""

    def command(self, obs: Observation) -> np.ndarray:
        """Desired damper forces from the observed extensions and rates, shape (4,), N
        (a single run takes :meth:`command_corners` itself, ``sim.runner``)."""
        return self.force(obs.ext, obs.ext_rate)

    def force(self, e: np.ndarray, ec: np.ndarray) -> np.ndarray:
        """Desired damper forces (the compiled surface, the hot path).

        Args:
            e: suspension extensions, shape (4,), m, corners FL RL FR RR.
            ec: extension rates, shape (4,), m/s.

        Returns:
            Forces, shape (4,), N; positive pushes body up and wheel down.
        """
        if type(e) is not np.ndarray or type(ec) is not np.ndarray:
            e = np.asarray(e, dtype=float)
            ec = np.asarray(ec, dtype=float)
        if e.ndim == 2:  # a stacked observation of N cars
            return self.force_stacked(e, ec)
        return np.array(self.command_corners(e.tolist(), ec.tolist()))

    def command_corners(self, e: list[float], ec: list[float]) -> list[float]:
        """:meth:`force` of one car on plain floats, corner by corner (numpy's per-call
        cost dominates on arrays of four): the hot path (:class:`controllers.base.CornerLaw`).

        Args:
            e: suspension extensions, 4 floats, m.
            ec: extension rates, 4 floats, m/s.

        Returns:
            Forces, 4 floats, N.

        Raises:
            ValueError: an input is NaN.
        """
        surface = self.surface
        flat = surface.flat
        anti = surface.flat_anti
        s = surface.scale
        n = surface.n
        top = n - 1
        last = n - 2
        out = []
        for (gx, gy, ku), ei, eci in zip(self._corners, e, ec, strict=True):
            # grid coordinates and cell indices, saturated at the domain; the
            # chained test is the common case and also rejects NaN
            x = ei * gx + s
            if 0.0 <= x < top:
                i = int(x)
            elif x >= top:
                x, i = top, last
            elif x < 0.0:
                x, i = 0.0, 0
            else:
                raise ValueError(f"fuzzy controller input is not a number: e = {e}")
            y = eci * gy + s
            if 0.0 <= y < top:
                j = int(y)
            elif y >= top:
                y, j = top, last
            elif y < 0.0:
                y, j = 0.0, 0
            else:
                raise ValueError(f"fuzzy controller input is not a number: ec = {ec}")
            fx = x - i
            fy = y - j
            k = i * n + j
            f00 = flat[k]
            if anti[k]:  # cell split along its anti-diagonal
                if fx + fy <= 1.0:
                    v = f00 + (flat[k + n] - f00) * fx + (flat[k + 1] - f00) * fy
                else:
                    f11 = flat[k + n + 1]
                    v = f11 + (flat[k + 1] - f11) * (1.0 - fx) + (flat[k + n] - f11) * (1.0 - fy)
            elif fx >= fy:  # main diagonal, lower triangle
                f10 = flat[k + n]
                v = f00 + (f10 - f00) * fx + (flat[k + n + 1] - f10) * fy
            else:  # main diagonal, upper triangle
                f01 = flat[k + 1]
                v = f00 + (f01 - f00) * fy + (flat[k + n + 1] - f01) * fx
            out.append(ku * v)
        return out

    def force_stacked(self, e: np.ndarray, ec: np.ndarray) -> np.ndarray:
        """Desired forces of N cars at once: :meth:`force`'s arithmetic on arrays.

        Every operation is the scalar path's, in the same order, on float64
        arrays (no fused or reordered arithmetic), so each car's forces equal
        :meth:`force` on its row bit for bit (tested). ``self._gx``,
        ``self._gy`` and ``self._ku`` may be stacked to (N, 4) by a batch.

        Args:
            e: suspension extensions, shape (N, 4), m.
            ec: extension rates, shape (N, 4), m/s.

        Returns:
            Forces, shape (N, 4), N.

        Raises:
            ValueError: an input is NaN.
        """
        surface = self.surface
        flat = surface.table.ravel()
        anti = surface.anti.ravel()
        s = surface.scale
        n = surface.n
        top = float(n - 1)
        x = e * self._gx + s
        y = ec * self._gy + s
        if np.isnan(x).any() or np.isnan(y).any():
            raise ValueError(f"fuzzy controller input is not a number: e = {e}, ec = {ec}")
        x = np.clip(x, 0.0, top)
        y = np.clip(y, 0.0, top)
        i = np.minimum(x.astype(np.intp), n - 2)
        j = np.minimum(y.astype(np.intp), n - 2)
        fx = x - i
        fy = y - j
        k = i * n + j
        f00 = flat[k]
        f01 = flat[k + 1]
        f10 = flat[k + n]
        f11 = flat[k + n + 1]
        v = np.where(
            anti[k],
            np.where(
                fx + fy <= 1.0,
                f00 + (f10 - f00) * fx + (f01 - f00) * fy,
                f11 + (f01 - f11) * (1.0 - fx) + (f10 - f11) * (1.0 - fy),
            ),
            np.where(
                fx >= fy,
                f00 + (f10 - f00) * fx + (f11 - f10) * fy,
                f00 + (f01 - f00) * fy + (f11 - f01) * fx,
            ),
        )
        return self._ku * v

    def force_reference(self, e: np.ndarray, ec: np.ndarray) -> np.ndarray:
        """The same forces from the exact :class:`MamdaniFIS` (slow; for tests).

        Args:
            e: extensions, shape (..., 4), m.
            ec: rates, shape (..., 4), m/s.

        Returns:
            Forces, shape (..., 4), N.
        """
        return self.ku * self.fis.evaluate(np.asarray(e) / self.ke, np.asarray(ec) / self.kec)


def skfuzzy_simulation(
    *,
    ke: float = 1.0,
    kec: float = 1.0,
    ku: float = 1.0,
    rules: Mapping[tuple[str, str], str] = PAPER_RULES,
    points: int = 601,
):
    """The same controller as a scikit-fuzzy ``ControlSystemSimulation`` (for tests, benchmarks).

    Antecedents ``e`` (domain ``[-ke, ke]``), ``ec`` (``[-kec, kec]``) and the
    consequent ``u`` (``[-ku, ku]``, centroid), each with the seven ``trimf``
    terms and the 49 rules. ``points`` samples per universe; with ``points - 1``
    a multiple of 6 every term vertex is a sample.

    Returns:
        ``skfuzzy.control.ControlSystemSimulation`` with caching off.
    """
    import skfuzzy as fuzz  # optional at run time: only the comparisons need it
    from skfuzzy import control as ctrl

    e = ctrl.Antecedent(np.linspace(-ke, ke, points), "e")
    ec = ctrl.Antecedent(np.linspace(-kec, kec, points), "ec")
    u = ctrl.Consequent(np.linspace(-ku, ku, points), "u", defuzzify_method="centroid")
    for var, k in ((e, ke), (ec, kec), (u, ku)):
        for label, c in zip(LABELS, TERM_CENTRES, strict=True):
            abc = [k * (c - TERM_HALF_WIDTH), k * c, k * (c + TERM_HALF_WIDTH)]
            var[label] = fuzz.trimf(var.universe, abc)
    system = ctrl.ControlSystem([ctrl.Rule(e[a] & ec[b], u[c]) for (a, b), c in rules.items()])
    return ctrl.ControlSystemSimulation(system, cache=False)


def _corner_vector(value: np.ndarray, label: str, *, allow_zero: bool = False) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (N_CORNERS,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or (not allow_zero and np.any(arr == 0)):
        raise UserError(f"{label} must be {'non-negative' if allow_zero else 'positive'}: {arr}")
    return arr


__all__ = [
    "FRONT_DOMAIN",
    "LABELS",
    "PAPER_RULES",
    "REAR_DOMAIN",
    "TABLE_CACHE_ENV",
    "TERM_CENTRES",
    "FuzzyController",
    "FuzzySurface",
    "MamdaniFIS",
    "build_table",
    "cached_table",
    "centroid_exact",
    "centroid_sampled",
    "membership",
    "rule_matrix",
    "skfuzzy_simulation",
]
