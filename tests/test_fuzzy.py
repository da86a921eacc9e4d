"""The paper's fuzzy controller: Table 1, the exact reference, the compiled surface.

Independent checks: scikit-fuzzy's ``ControlSystem`` built from the same terms
and rules; the centroid's definition on a fine sampled universe; the rule
table's odd symmetry; where each rule must fire.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.base import Controller, Observation
from controllers.fuzzy import (
    FRONT_DOMAIN,
    LABELS,
    PAPER_RULES,
    REAR_DOMAIN,
    TERM_CENTRES,
    FuzzyController,
    MamdaniFIS,
    centroid_exact,
    centroid_sampled,
    membership,
    rule_matrix,
    skfuzzy_simulation,
)
from models.conventions import IS_FRONT

NEG = {"NB": "PB", "NM": "PM", "NS": "PS", "ZE": "ZE", "PS": "NS", "PM": "NM", "PB": "NB"}
# Centroid of each output term alone at full strength, on the universe [-1, 1]:
# interior triangles are symmetric (centroid = centre); the end terms keep only
# their inner half, a right triangle from 2/3 to 1 with centroid 2/3 + 2/9 = 8/9.
TERM_CENTROID = dict(zip(LABELS, TERM_CENTRES, strict=True)) | {"NB": -8 / 9, "PB": 8 / 9}

finite = st.floats(-3.0, 3.0, allow_nan=False)


@functools.cache
def fis() -> MamdaniFIS:
    return MamdaniFIS()


@functools.cache
def controller() -> FuzzyController:
    return FuzzyController.paper()


# --- Table 1 -------------------------------------------------------------------------------


def test_table_has_49_rules_with_valid_labels() -> None:
    assert len(PAPER_RULES) == 49
    assert {key for key in PAPER_RULES} == {(a, b) for a in LABELS for b in LABELS}
    assert set(PAPER_RULES.values()) <= set(LABELS)


def test_table_spot_entries_as_printed() -> None:
    # corners and centre of the printed table (columns E = PB..NB, rows EC = NB..PB)
    assert PAPER_RULES[("PB", "NB")] == "PM"  # top-left
    assert PAPER_RULES[("NB", "NB")] == "NM"  # top-right
    assert PAPER_RULES[("PB", "PB")] == "PM"  # bottom-left
    assert PAPER_RULES[("NB", "PB")] == "NM"  # bottom-right
    assert PAPER_RULES[("ZE", "ZE")] == "ZE"  # "when E and EC equal 0, keep the status quo"
    assert PAPER_RULES[("PS", "NB")] == "ZE"
    assert PAPER_RULES[("PB", "ZE")] == "PB"
    assert PAPER_RULES[("NS", "NM")] == "NM"


def test_table_is_odd_symmetric() -> None:
    for (e, ec), u in PAPER_RULES.items():
        assert PAPER_RULES[(NEG[e], NEG[ec])] == NEG[u], (e, ec)


def test_rule_matrix_rejects_bad_tables() -> None:
    rules = dict(PAPER_RULES)
    del rules[("ZE", "ZE")]
    with pytest.raises(ValueError, match="lacks 1 entries"):
        rule_matrix(rules)
    with pytest.raises(ValueError, match="unknown label"):
        rule_matrix(dict(PAPER_RULES) | {("ZE", "ZE"): "XX"})


# --- terms and centroid --------------------------------------------------------------------


def test_terms_partition_unity_and_peak_at_centres() -> None:
    x = np.linspace(-1.0, 1.0, 1001)
    mu = membership(x)
    np.testing.assert_allclose(mu.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(membership(TERM_CENTRES), np.eye(7), atol=1e-12)
    # beyond the universe the inputs saturate: the end terms read 1
    ends = membership(TERM_CENTRES[[0, -1]])
    np.testing.assert_array_equal(membership(np.array([-5.0, 5.0])), ends)


def test_exact_centroid_matches_fine_sampled_centroid() -> None:
    # Arbitrary firing vectors, not only those the rules produce. The sampled
    # centroid integrates the piecewise-linear interpolant of 40001 samples;
    # kinks between samples cost O(h^2) = O(2.5e-9) each, so 1e-7 is ample.
    rng = np.random.default_rng(7)
    w = rng.uniform(0.0, 1.0, (120, 7)) * (rng.uniform(size=(120, 7)) < 0.6)
    w[:, 3] += 0.05  # something always fires
    exact = centroid_exact(w)
    sampled = centroid_sampled(w, np.linspace(-1.0, 1.0, 40001))
    np.testing.assert_allclose(exact, sampled, atol=1e-7)


# --- against scikit-fuzzy ------------------------------------------------------------------


# scikit-fuzzy 0.5 passes np.maximum's output positionally (deprecated in numpy 2).
@pytest.mark.filterwarnings("ignore:Passing more than 2 positional:DeprecationWarning")
@pytest.mark.parametrize("domain", [FRONT_DOMAIN, REAR_DOMAIN], ids=["front", "rear"])
def test_matches_scikit_fuzzy(domain: tuple[float, float, float]) -> None:
    # 601 samples per universe put every term vertex (multiples of 1/3) on a
    # sample, so scikit-fuzzy's only error is sampling the aggregated output
    # between kinks: measured 6.3e-6 of the half-range. The bar is 1e-3;
    # 1e-4 keeps a 15x margin and still fails a wrong rule or term.
    ke, kec, ku = domain
    rng = np.random.default_rng(3)
    grid = np.linspace(-1.0, 1.0, 13)  # term centres and mid-points
    E = np.concatenate((rng.uniform(-1, 1, 250), np.repeat(grid, 13)))
    EC = np.concatenate((rng.uniform(-1, 1, 250), np.tile(grid, 13)))
    sim = skfuzzy_simulation(ke=ke, kec=kec, ku=ku, points=601)
    sim.input["e"] = E * ke
    sim.input["ec"] = EC * kec
    sim.compute()
    theirs = sim.output["u"] / ku
    ours = fis().evaluate(E, EC)
    assert np.max(np.abs(ours - theirs)) <= 1e-4
    # and the controller's scaling (eq. 3) puts the same numbers in newtons
    corner = 0 if domain == FRONT_DOMAIN else 1
    e4 = np.zeros((len(E), 4))
    ec4 = np.zeros((len(E), 4))
    e4[:, corner] = E * ke
    ec4[:, corner] = EC * kec
    newton = controller().force_reference(e4, ec4)[:, corner]
    assert np.max(np.abs(newton - sim.output["u"])) <= 1e-3 * ku


# --- properties of the exact reference -----------------------------------------------------


def test_each_rule_fires_where_it_should() -> None:
    # At the node (c_e, c_ec) only that rule has strength 1 and all others 0, so
    # the output is exactly the centroid of its consequent term alone.
    table = rule_matrix(PAPER_RULES)
    for i, e in enumerate(LABELS):
        for j, ec in enumerate(LABELS):
            E, EC = np.array([TERM_CENTRES[i]]), np.array([TERM_CENTRES[j]])
            w = fis().firing(E, EC)[0]
            np.testing.assert_allclose(w, np.eye(7)[table[i, j]], atol=1e-12)
            expected = TERM_CENTROID[PAPER_RULES[(e, ec)]]
            assert fis().evaluate(E, EC)[0] == pytest.approx(expected, abs=1e-12), (e, ec)
            # the compiled surface has these nodes on its grid
            assert controller().surface.evaluate(E, EC)[0] == pytest.approx(expected, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(E=finite, EC=finite)
def test_odd_symmetry(E: float, EC: float) -> None:
    u = fis().evaluate(E, EC)
    assert fis().evaluate(-E, -EC) == pytest.approx(-u, abs=1e-12)
    s = controller().surface
    assert s.evaluate(-E, -EC) == pytest.approx(-s.evaluate(E, EC), abs=1e-12)


def test_zero_at_origin() -> None:
    assert abs(fis().evaluate(0.0, 0.0)) < 1e-12
    np.testing.assert_allclose(controller().force(np.zeros(4), np.zeros(4)), 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(E=st.floats(1.0, 1e6), EC=finite, sign=st.sampled_from([-1.0, 1.0]))
def test_saturates_beyond_the_domain(E: float, EC: float, sign: float) -> None:
    assert fis().evaluate(sign * E, EC) == fis().evaluate(sign, EC)
    assert fis().evaluate(EC, sign * E) == fis().evaluate(EC, sign)
    ke, kec, _ = FRONT_DOMAIN
    big = controller().force(np.full(4, sign * E * ke), np.full(4, EC * kec))
    edge = controller().force(np.full(4, sign * ke), np.full(4, EC * kec))
    np.testing.assert_array_equal(big, edge)


def test_surface_slopes_upward_near_origin() -> None:
    # docs/paper.md: under the adopted sign convention the table behaves like
    # negative stiffness and negative damping near the origin.
    assert fis().evaluate(0.1, 0.0) > 0.0
    assert fis().evaluate(0.0, 0.1) > 0.0


# --- the compiled hot path -----------------------------------------------------------------


def test_compiled_surface_matches_reference_on_dense_grid_and_random_points() -> None:
    # Floor from the issue: 2e-3 of the output half-range. The kink-aligned
    # interpolation is second order: measured 4.3e-4 at n = 601. Assert 1e-3,
    # which a bilinear table of the same size (2.9e-3) would fail.
    surface = controller().surface
    g = np.linspace(-1.0, 1.0, 557)  # 557 is not a multiple of the 601 grid: points fall off-node
    E, EC = np.meshgrid(g, g, indexing="ij")
    err_grid = np.max(np.abs(surface.evaluate(E, EC) - fis().evaluate(E, EC)))
    rng = np.random.default_rng(11)
    R = rng.uniform(-1.1, 1.1, (2, 50_000))
    err_rand = np.max(np.abs(surface.evaluate(*R) - fis().evaluate(*R)))
    assert err_grid <= 1e-3
    assert err_rand <= 1e-3


def test_scalar_hot_path_equals_vectorised_lookup() -> None:
    # Same arithmetic in Python floats and in numpy: equal to rounding.
    ctl = controller()
    rng = np.random.default_rng(5)
    e = rng.uniform(-0.06, 0.06, (500, 4))
    ec = rng.uniform(-1.5, 1.5, (500, 4))
    fast = np.array([ctl.force(a, b) for a, b in zip(e, ec, strict=True)])
    vec = ctl.ku * ctl.surface.evaluate(e / ctl.ke, ec / ctl.kec)
    np.testing.assert_allclose(fast, vec, rtol=0, atol=1e-9)
    ref = ctl.force_reference(e, ec)
    assert np.max(np.abs(fast - ref) / ctl.ku) <= 1e-3


def test_paper_domains_per_corner() -> None:
    ctl = controller()
    front = np.asarray(IS_FRONT)
    np.testing.assert_array_equal(ctl.ke, 0.04)
    np.testing.assert_array_equal(ctl.kec, np.where(front, 0.5, 1.0))
    np.testing.assert_array_equal(ctl.ku, np.where(front, 300.0, 400.0))
    # E = 1 at EC = 0 fires (PB, ZE) -> PB alone: u = k_u * 8/9 at each corner
    force = ctl.force(np.full(4, 0.04), np.zeros(4))
    np.testing.assert_allclose(force, ctl.ku * 8 / 9, atol=1e-9)


def test_controller_protocol_and_command() -> None:
    ctl = controller()
    assert isinstance(ctl, Controller)
    assert ctl.name == "fuzzy"
    rng = np.random.default_rng(2)
    ext, rate = rng.uniform(-0.03, 0.03, 4), rng.uniform(-0.4, 0.4, 4)
    obs = Observation(
        t=0.0,
        ext=ext,
        ext_rate=rate,
        body_vel=np.zeros(4),
        wheel_vel=np.zeros(4),
        body_acc=np.zeros(4),
        x=np.zeros(7),
        xdot=np.zeros(7),
        road=np.zeros(4),
    )
    ctl.reset()
    np.testing.assert_array_equal(ctl.command(obs), ctl.force(ext, rate))
    np.testing.assert_array_equal(ctl.force(list(ext), list(rate)), ctl.force(ext, rate))


def test_bad_table_size_is_rejected() -> None:
    with pytest.raises(ValueError, match="multiple of 12"):
        FuzzyController.paper(table_size=600)
