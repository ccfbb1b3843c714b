"""vansfem.ibm.indicator: the indicator α, its combination, the rigid velocity and the grain weights.

References: the profile definition of seed §1.2 (α(d/2 + l_c − σ) = ½, width 2σ; R_o: l_c = σ,
R_i: l_c = 0) and its exact volume 4π/3 r_½³ + 4π r_½ σ² (1 − 8/π²) (docs/ibm.md, derived by
integrating the sine profile in spherical shells).
"""

import math

import numpy as np
import pytest

from vansfem.ibm.indicator import (
    GrainIndicator,
    InterfaceModel,
    alpha_profile,
    solid_fraction_ratio,
    solid_volume,
)


def brute_force(pts, x, radius, v, omega, model, box=None, combine="sum"):
    """α, ū by direct evaluation over all points and grains (minimum image in a periodic box)."""
    n, m = pts.shape[0], x.shape[0]
    al = np.zeros((m, n))
    vel = np.zeros((m, n, 3))
    for j in range(m):
        r = pts - x[j]
        if box is not None:
            r -= box * np.round(r / box)
        dist = np.linalg.norm(r, axis=1)
        al[j] = np.where(dist < model.support(radius[j]),
                         alpha_profile(dist, model.r_half(radius[j]), model.sigma), 0.0)
        vel[j] = v[j] + np.cross(omega[j], r)
    s = al.sum(axis=0)
    alpha = np.minimum(1.0, s) if combine == "sum" else 1.0 - np.prod(1.0 - al, axis=0)
    ubar = np.where(s[:, None] > 0, np.einsum("jn,jnk->nk", al, vel) / np.where(s > 0, s, 1)[:, None], 0)
    return alpha, ubar, al


def test_profile_definition():
    sigma, radius = 0.05, 0.5
    for model, lc in ((InterfaceModel.ro(sigma), sigma), (InterfaceModel.ri(sigma), 0.0)):
        rh = radius + lc - sigma
        assert model.r_half(radius) == pytest.approx(rh)
        assert alpha_profile(rh, rh, sigma) == pytest.approx(0.5, abs=1e-15)
        assert alpha_profile(rh - sigma, rh, sigma) == pytest.approx(1.0, abs=1e-15)
        assert alpha_profile(rh + sigma, rh, sigma) == pytest.approx(0.0, abs=1e-15)
        assert model.support(radius) == pytest.approx(rh + sigma)
        # C1: one-sided slopes vanish at both ends of the transition
        eps = 1e-6 * sigma
        for end in (rh - sigma, rh + sigma):
            slope = (alpha_profile(end + eps, rh, sigma) - alpha_profile(end - eps, rh, sigma)) / (2 * eps)
            assert abs(slope) < 1e-4 / sigma
    # R_i: α vanishes on the contact sphere; R_o: α = 1/2 there
    assert alpha_profile(radius, InterfaceModel.ri(sigma).r_half(radius), sigma) == 0.0
    assert alpha_profile(radius, InterfaceModel.ro(sigma).r_half(radius), sigma) == pytest.approx(0.5)


def test_exact_volume_against_radial_quadrature():
    # ∫ α 4π r² dr with a fine composite Simpson rule
    for model in (InterfaceModel.ro(0.065), InterfaceModel.ri(0.065), InterfaceModel(0.03, 0.01)):
        radius = 0.5
        r = np.linspace(0.0, model.support(radius), 200001)
        f = alpha_profile(r, model.r_half(radius), model.sigma) * 4 * np.pi * r**2
        hh = r[1] - r[0]
        simpson = hh / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())
        assert solid_volume(radius, model) == pytest.approx(simpson, rel=1e-10)


def test_solid_fraction_ratio_figure_5a_trends():
    s = np.array([0.0325, 0.065])
    ro = solid_fraction_ratio(s, 1.0)
    ri = solid_fraction_ratio(s, 0.0)
    # seed §2.2: R_o gives φ_solid|i > φ_i, increasing with σ; R_i gives φ_solid|i < φ_i, decreasing
    assert np.all(ro > 1) and ro[1] > ro[0]
    assert np.all(ri < 1) and ri[1] < ri[0]
    # both → 1 as σ → 0
    assert solid_fraction_ratio(1e-9, 1.0) == pytest.approx(1.0, abs=1e-8)
    assert solid_fraction_ratio(1e-9, 0.0) == pytest.approx(1.0, abs=1e-8)
    # closed forms: R_o 1 + 12 s² (1 − 8/π²) ; R_i (1 − 2s)³ + 12 s² (1 − 2s)(1 − 8/π²)
    k = 1 - 8 / math.pi**2
    assert ro == pytest.approx(1 + 12 * s**2 * k, rel=1e-14)
    assert ri == pytest.approx((1 - 2 * s) ** 3 + 12 * s**2 * (1 - 2 * s) * k, rel=1e-14)


@pytest.mark.parametrize("combine", ["sum", "union"])
def test_kernel_matches_brute_force_with_overlaps_and_periodic_images(combine):
    rng = np.random.default_rng(3)
    pts = rng.random((40000, 3))
    model = InterfaceModel.ro(0.04)
    ind = GrainIndicator(pts, model, periodic=(True, True, True), combine=combine)
    # three grains: two in near contact (overlapping shells), one across the periodic corner
    x = np.array([[0.5, 0.5, 0.5], [0.69, 0.52, 0.5], [0.02, 0.97, 0.03]])
    radius = np.array([0.1, 0.09, 0.12])
    v = rng.normal(size=(3, 3))
    omega = rng.normal(size=(3, 3))
    ind.update(x, radius, v, omega)
    alpha, ubar, al = brute_force(pts, x, radius, v, omega, model, box=1.0, combine=combine)
    assert np.max(np.abs(ind.alpha - alpha)) < 1e-14
    assert np.max(np.abs(ind.velocity - ubar)) < 1e-12
    assert np.max(ind.alpha) <= 1.0
    assert np.any(np.sum(al > 0, axis=0) >= 2)                      # overlaps really occur
    # weights: a partition of unity on every touched point, w_j = α_j / Σ α_k
    wsum = np.zeros(pts.shape[0])
    np.add.at(wsum, ind.entries_point, ind.entries_weight)
    touched = np.sum(al, axis=0) > 0
    assert np.max(np.abs(wsum[touched] - 1.0)) < 1e-14
    # only the points inside some support were touched
    assert int(np.count_nonzero(touched)) == ind._touched.shape[0]


def test_update_resets_only_previous_points_and_tracks_motion():
    rng = np.random.default_rng(4)
    pts = rng.random((30000, 3))
    model = InterfaceModel.ri(0.03)
    ind = GrainIndicator(pts, model)
    x = np.array([[0.3, 0.3, 0.3]])
    for step in range(5):
        x = x + 0.07
        ind.update(x, np.array([0.1]))
        alpha, _, _ = brute_force(pts, x, np.array([0.1]), np.zeros((1, 3)), np.zeros((1, 3)), model)
        assert np.max(np.abs(ind.alpha - alpha)) < 1e-14, step
    # the touched set is the support only (≈ 4/3 π 0.1³ of the unit cube)
    assert ind._touched.shape[0] == pytest.approx(30000 * 4 / 3 * np.pi * 0.1**3, rel=0.1)


def test_grain_sums_and_moments():
    rng = np.random.default_rng(5)
    pts = rng.random((20000, 3))
    model = InterfaceModel.ro(0.03)
    ind = GrainIndicator(pts, model)
    x = np.array([[0.3, 0.5, 0.5], [0.7, 0.5, 0.5]])
    ind.update(x, np.array([0.12, 0.12]))
    ones = np.ones(pts.shape[0])
    s = ind.grain_sum(ones)
    # grains far apart: each weight is 1 on its own support points
    for j in range(2):
        inside = np.linalg.norm(pts - x[j], axis=1) < model.support(0.12)
        assert s[j] == pytest.approx(np.count_nonzero(inside))
    vals = rng.normal(size=(pts.shape[0], 3))
    mom = ind.grain_moment(vals)
    inside = np.linalg.norm(pts - x[0], axis=1) < model.support(0.12)
    ref = np.cross(pts[inside] - x[0], vals[inside]).sum(axis=0)
    assert mom[0] == pytest.approx(ref, rel=1e-12)


def test_bad_input_is_rejected_by_name():
    with pytest.raises(ValueError, match="sigma"):
        InterfaceModel(0.0, 0.0)
    with pytest.raises(ValueError, match="contact_length"):
        InterfaceModel(0.01, 0.02)
    with pytest.raises(ValueError, match="interface name"):
        InterfaceModel.named("Rx", 0.01)
    pts = np.random.default_rng(0).random((100, 3))
    with pytest.raises(ValueError, match="combine"):
        GrainIndicator(pts, InterfaceModel.ro(0.01), combine="max")
    ind = GrainIndicator(pts, InterfaceModel.ri(0.05))
    with pytest.raises(ValueError, match="radius"):
        ind.update(np.zeros((1, 3)), np.array([0.09]))         # r_½ − σ < 0: α never reaches 1
    with pytest.raises(ValueError, match="radius has"):
        ind.update(np.zeros((2, 3)), np.array([0.2]))


def test_ro_shells_of_touching_grains_never_exceed_one():
    # R_o: α(R + s) + α(R − s) = 1 and r_1 + r_2 ≥ d between non-overlapping grains, so Σ α_j ≤ 1:
    # min(1, Σ α_j) caps nothing unless the DEM lets grains overlap
    rng = np.random.default_rng(6)
    pts = rng.random((50000, 3))
    model = InterfaceModel.ro(0.03)
    ind = GrainIndicator(pts, model)
    x = np.array([[0.35, 0.5, 0.5], [0.65, 0.5, 0.5], [0.5, 0.5 + 0.3 * np.sqrt(0.75), 0.5]])
    ind.update(x, np.full(3, 0.15))                    # three grains in mutual contact
    s = np.zeros(pts.shape[0])
    np.add.at(s, ind.entries_point, ind.entries_alpha)
    assert s.max() <= 1.0 + 1e-12
    assert np.sum(s > 0.9) > 0 and np.any(np.bincount(ind.entries_point) >= 2)
    # an overlap of 2 % of d does exceed 1, and the cap holds α at 1
    x[1, 0] -= 0.006
    ind.update(x, np.full(3, 0.15))
    s = np.zeros(pts.shape[0])
    np.add.at(s, ind.entries_point, ind.entries_alpha)
    assert s.max() > 1.0 and ind.alpha.max() == 1.0
