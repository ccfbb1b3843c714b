"""vansfem.ibm.upscaling: Gaussian averages, the drag coefficient, the sliding window and the fits.

Checks against exact properties: a symmetric Gaussian average reproduces a linear field at its centre;
the average of a uniform field is that field; a uniform lattice of grains with drag −κΔ each gives
β = n κ (n the number density); fits recover the ξ of (3.1) and the ζ of (3.2) used to generate the
data (seed: ζ = 16), within their standard errors when noise is added; the stresses of (3.4)–(3.5) and
(3.7) against closed forms (Newtonian shear gives η, rigid motion no deviatoric stress, a stresslet force
distribution its first moment); the periodic window's mass; `compare_closure` with the closures' own
signatures.
"""

import numpy as np
import pytest

from vansfem.ibm.upscaling import (
    NodalSamples,
    compare_closure,
    deviatoric,
    drag_coefficient,
    effective_viscosity,
    fit_xi,
    fit_zeta,
    gaussian_average_fields,
    gaussian_weight,
    sliding_window,
    stress_averages,
    tensor_norm,
)
from vansfem.vans import closures


def grid(n, L, z=1.0):
    g = (np.arange(n) + 0.5) * L / n
    X, Y = np.meshgrid(g, g, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 0.5 * z)])
    return pts, np.full(pts.shape[0], (L / n) ** 2 * z)


def test_weight_cutoff_and_symmetry():
    p = np.array([[0.0, 0.0, 5.0], [2.9, 0.0, -1.0], [3.1, 0.0, 0.0], [0.0, -2.9, 0.0]])
    w = gaussian_weight(p, np.zeros(2), 1.0)
    assert w[0] == 1.0 and w[2] == 0.0                   # z-invariant; cut at 3 s
    assert w[1] == pytest.approx(np.exp(-0.5 * 2.9**2)) and w[3] == pytest.approx(w[1])
    with pytest.raises(ValueError, match="std"):
        gaussian_weight(p, np.zeros(2), 0.0)


def test_linear_field_and_uniform_lattice_drag():
    d = 1.0
    L = 12.0
    nodes, vol = grid(240, L)
    u = np.column_stack([0.3 + 0.1 * nodes[:, 0] - 0.05 * nodes[:, 1], 0.2 * nodes[:, 1],
                         np.zeros(nodes.shape[0])])
    alpha = np.full(nodes.shape[0], 0.4)
    # grains on a square lattice of spacing a (one layer of depth 1): number density n = 1/a²
    a = 0.25
    gx, _ = grid(int(L / a), L)
    n_density = 1.0 / a**2
    vp = np.array([1.0, -0.5, 0.0])
    uf_c = np.array([0.3 + 0.1 * 6.0 - 0.05 * 6.0, 0.2 * 6.0, 0.0])
    kappa = 0.7
    drag = np.tile(-kappa * (vp - uf_c), (gx.shape[0], 1))
    avg = gaussian_average_fields(np.array([[6.0, 6.0]]), nodes, vol, alpha, u, gx,
                                  np.full(gx.shape[0], np.pi / 6), np.tile(vp, (gx.shape[0], 1)), drag,
                                  std=d)
    assert avg.phi[0] == pytest.approx(0.4, rel=1e-12)
    assert avg.u_f[0] == pytest.approx(uf_c, abs=1e-12)   # symmetric weights: exact for linear u
    assert avg.v_p[0] == pytest.approx(vp, rel=1e-12)
    assert drag_coefficient(avg)[0] == pytest.approx(n_density * kappa, rel=1e-3)


def test_sliding_window_recovers_a_linear_law():
    rng = np.random.default_rng(0)
    phi = rng.uniform(0.0, 0.6, 4000)
    y = 3.0 + 10.0 * phi + rng.normal(0, 0.5, phi.size)
    c = np.array([0.2, 0.3, 0.4])
    mean, err, n_eff = sliding_window(phi, y, c, 0.03)
    assert np.all(np.abs(mean - (3 + 10 * c)) < 4 * err)
    assert np.all(err < 0.05) and np.all(n_eff > 100)


def test_fits_recover_xi_and_zeta():
    phi = np.linspace(0.05, 0.55, 30)
    beta = closures.drag_lacaze(phi, 1.0, 1.0, xi=2.0)         # β d²/η with η = d = 1
    exact = fit_xi(phi, beta)
    assert exact.value == pytest.approx(2.0, abs=1e-12) and exact.rms < 1e-12
    rng = np.random.default_rng(1)
    noisy = fit_xi(phi, beta * np.exp(rng.normal(0, 0.05, phi.size)))
    assert abs(noisy.value - 2.0) < 3 * noisy.error
    eta = closures.viscosity_ratio_series(phi, order=3, zeta=16.0)
    assert fit_zeta(phi, eta).value == pytest.approx(16.0, rel=1e-12)
    cmp = compare_closure(phi, beta, lambda p: closures.drag_lacaze(p, 1.0, 1.0, xi=2.0), "xi=2")
    assert cmp["rms_deviation"] < 1e-14
    cmp1 = compare_closure(phi, beta, lambda p: closures.drag_lacaze(p, 1.0, 1.0, xi=1.0), "xi=1")
    assert np.all(cmp1["deviation"] > 0)                        # ξ = 1 under-predicts ξ = 2 data


# ---- stresses (3.4)–(3.5), effective viscosity (3.7), periodic window, closures' real signatures ----


def layer_samples(n=120, L=12.0, u=None, grad=None, p=None, alpha=None, rho=0.0, eta=0.7):
    """One z-layer of nodes (the window is z-invariant) with the given nodal fields and no grains."""
    nodes, vol = grid(n, L)
    m = nodes.shape[0]
    z3 = np.zeros((m, 3))
    return NodalSamples(
        nodes=nodes, volumes=vol, alpha=np.zeros(m) if alpha is None else alpha,
        u=z3 if u is None else u(nodes), grad_u=np.zeros((m, 3, 3)) if grad is None else grad(nodes),
        p=np.zeros(m) if p is None else p(nodes), accel=z3.copy(), entry_point=np.zeros(0, int),
        entry_grain=np.zeros(0, int), entry_r=np.zeros((0, 3)), entry_alpha=np.zeros(0),
        entry_force=np.zeros((0, 3)), grain_x=np.zeros((0, 3)), grain_volume=np.zeros(0),
        grain_v=np.zeros((0, 3)), grain_drag=np.zeros((0, 3)), rho=rho, eta=eta)


def shear(gamma):
    def u(x):
        return np.column_stack([gamma * x[:, 1], np.zeros(len(x)), np.zeros(len(x))])

    def g(x):
        G = np.zeros((len(x), 3, 3))
        G[:, 0, 1] = gamma
        return G
    return u, g


def test_newtonian_simple_shear_gives_eta_and_the_reynolds_stress_of_the_window():
    gamma, eta = 0.37, 0.7
    u, g = shear(gamma)
    # Stokes (ρ = 0): S = −pI + η(∇u + ∇uᵀ), so (3.7) with ‖A‖ = sqrt(½ A:A) gives η to round-off
    s0 = layer_samples(u=u, grad=g, p=lambda x: np.full(len(x), 3.0), eta=eta)
    av = stress_averages(s0, np.array([[6.0, 6.0], [5.3, 6.4]]), std=1.0)
    assert effective_viscosity(av.S, av.grad_u) == pytest.approx([eta, eta], rel=1e-13)
    assert tensor_norm(av.grad_u + np.swapaxes(av.grad_u, 1, 2)) == pytest.approx([gamma, gamma], rel=1e-13)
    # with inertia the window sees the mean shear as a velocity fluctuation: (3.5a)'s −ρ(u − ⟨u⟩_f)² gives
    # S_xx = −p − ργ²⟨(y − Y)²⟩_w = −p − ργ²s² for a Gaussian of std s (cut at 8 s; the box edge at 6 s
    # truncates it at the e^{−18} ≈ 10⁻⁸ level)
    rho = 2.0
    s1 = layer_samples(u=u, grad=g, p=lambda x: np.full(len(x), 3.0), rho=rho, eta=eta)
    av1 = stress_averages(s1, np.array([[6.0, 6.0]]), std=1.0, cutoff=8.0)
    assert av1.S_f[0, 0, 0] == pytest.approx(-3.0 - rho * gamma**2 * 1.0, rel=1e-7)
    assert av1.S_f[0, 0, 1] == pytest.approx(eta * gamma, rel=1e-12)
    assert av1.u_f[0] == pytest.approx([gamma * 6.0, 0, 0], rel=1e-12)


def test_rigid_motion_has_no_deviatoric_stress():
    # rotation ω × x (Stokes): ∇u antisymmetric, τ = 0 and no strain rate (η_eff undefined: NaN)
    w = 0.8

    def rot(x):
        return np.column_stack([-w * x[:, 1], w * x[:, 0], np.zeros(len(x))])

    def grot(x):
        G = np.zeros((len(x), 3, 3))
        G[:, 0, 1], G[:, 1, 0] = -w, w
        return G
    av = stress_averages(layer_samples(u=rot, grad=grot, p=lambda x: np.full(len(x), 1.5)),
                         np.array([[6.0, 6.0]]), std=1.0)
    assert np.abs(deviatoric(av.S)).max() < 1e-14
    assert np.isnan(effective_viscosity(av.S, av.grad_u)[0])
    # translation with inertia: no fluctuation about ⟨u⟩_f, S = −pI exactly
    av = stress_averages(layer_samples(u=lambda x: np.tile([0.3, -0.2, 0.1], (len(x), 1)), rho=3.0,
                                       p=lambda x: np.full(len(x), 1.5)), np.array([[6.0, 6.0]]), std=1.0)
    assert np.abs(av.S - (-1.5 * np.eye(3))).max() < 1e-14


def test_particle_stress_of_a_stresslet_force_distribution():
    # f_j = −c exp(−r²/2a²) E·r around a grain at the origin (E not symmetric, to check the order of ⊗):
    # (3.5b) ⟨S⟩_p,ik = −(1/W) ∫ r_i f_k = (c/W) E_ki ∫ r_i² e^{−r²/2a²} d³r = (c/W) (2π)^{3/2} a⁵ E_ki,
    # and the acceleration term ρ α_j Du/Dt with α_j = exp(−r²/2a²), Du/Dt = E·r gives ρ(2π)^{3/2}a⁵Eᵀ/W.
    # A smooth, fast-decaying integrand: the midpoint rule is spectrally accurate.
    a, H, n = 0.5, 4.0, 64
    g = (np.arange(n) + 0.5) * 2 * H / n - H
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    M = np.full(X.shape[0], (2 * H / n) ** 3)
    E = np.array([[0.3, 1.0, 0.0], [-0.4, 0.1, 0.2], [0.5, 0.0, -0.4]])
    c, rho = 2.5, 1.7
    gauss = np.exp(-0.5 * np.sum(X**2, axis=1) / a**2)
    Er = X @ E.T
    m = X.shape[0]
    idx = np.arange(m)
    for accel_term in (False, True):
        s = NodalSamples(
            nodes=X, volumes=M, alpha=np.zeros(m), u=np.zeros((m, 3)), grad_u=np.zeros((m, 3, 3)),
            p=np.zeros(m), accel=Er if accel_term else np.zeros((m, 3)), entry_point=idx,
            entry_grain=np.zeros(m, int), entry_r=X, entry_alpha=gauss,
            entry_force=np.zeros((m, 3)) if accel_term else -c * gauss[:, None] * Er * M[:, None],
            grain_x=np.zeros((1, 3)), grain_volume=np.ones(1), grain_v=np.zeros((1, 3)),
            grain_drag=np.zeros((1, 3)), rho=rho, eta=1.0)
        av = stress_averages(s, np.zeros((1, 2)), std=1e6, cutoff=3.0)    # w = 1 to 10⁻¹²
        W = M.sum()
        ref = (rho if accel_term else c) * (2 * np.pi) ** 1.5 * a**5 * E.T / W
        assert np.abs(av.S_p[0] - ref).max() < 1e-10 * np.abs(ref).max()


def test_periodic_window_has_the_same_mass_everywhere():
    # a periodic window is a Gaussian on the torus: Σ_v w M_v = 2πs²(1 − e^{−9/2}) L_z wherever its centre
    # is (here 3s > half the period: points are counted through several images)
    nodes, vol = grid(300, 3.0)
    exact = 2 * np.pi * (1 - np.exp(-4.5))
    for c in ([1.5, 1.5], [0.05, 2.97], [0.0, 0.0]):
        w = gaussian_weight(nodes, np.array(c), 1.0, period=(3.0, 3.0))
        assert float(w @ vol) == pytest.approx(exact, rel=2e-4)     # midpoint error of the cut at 3s
    with pytest.raises(ValueError, match="period"):
        gaussian_weight(nodes, np.zeros(2), 1.0, period=(3.0, 0.0))


def test_compare_closure_accepts_the_closures_real_signatures():
    phi = np.linspace(0.05, 0.5, 10)
    beta = closures.drag_lacaze(phi, 1.0, 1.0, xi=2.0)
    assert compare_closure(phi, beta, closures.drag_lacaze, eta=1.0, d=1.0, xi=2.0)["rms_deviation"] < 1e-14
    law = closures.DragLaw("lacaze", 2.0)
    assert compare_closure(phi, beta, law, eta=1.0, d=1.0)["rms_deviation"] < 1e-14
    eta = closures.viscosity_ratio_series(phi, order=2)
    assert compare_closure(phi, eta, closures.viscosity_ratio_series, order=2)["rms_deviation"] < 1e-14
    assert compare_closure(phi, eta, closures.ViscosityLaw("series", 2))["rms_deviation"] < 1e-14
