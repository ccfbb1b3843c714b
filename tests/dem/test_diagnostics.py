"""Collapse diagnostics against closed forms (docs/design.md §2, seed §2.1)."""

import math

import numpy as np
import pytest

from dem.diagnostics import (
    CollapseGeometry,
    TimeSeriesRecorder,
    centre_of_mass,
    front_position,
    kinetic_energy,
    load_profiles,
    load_timeseries,
    plot_collapse,
    potential_energy,
    rotational_energy,
    surface_profile,
    t95,
)

D = 1e-3
RHO = 2500.0


def block(nx=16, ny=8, nz=5, d=D):
    """Simple cubic block of equal spheres filling [0, nx d] x [0, ny d] x [0, nz d] exactly."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    x = (np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) + 0.5) * d
    r = np.full(x.shape[0], 0.5 * d)
    m = RHO * 4.0 / 3.0 * math.pi * r**3
    return x, r, m, 0.4 * m * r**2


def test_block_centre_of_mass_and_energies_are_exact():
    x, r, m, inertia = block()
    L_i, H_i = 16 * D, 8 * D
    com = centre_of_mass(x, m)
    # A uniform block [0, L_i] x [0, H_i]: X_g = L_i/2, Y_g = H_i/2, so (2X_g - L_i)/L_i = 0 (seed §2.1).
    assert com[0] == pytest.approx(L_i / 2, rel=1e-14)
    assert com[1] == pytest.approx(H_i / 2, rel=1e-14)
    M = m.sum()
    assert potential_energy(x, m, 9.81) == pytest.approx(M * 9.81 * H_i / 2, rel=1e-13)
    v = np.tile([0.3, -0.4, 0.0], (x.shape[0], 1))  # |v| = 0.5 m/s
    assert kinetic_energy(v, m) == pytest.approx(0.5 * M * 0.25, rel=1e-13)
    w = np.tile([0.0, 0.0, 20.0], (x.shape[0], 1))
    # E_rot = 1/2 sum I w^2, I = 2/5 m r^2 for a solid sphere.
    assert rotational_energy(w, inertia) == pytest.approx(0.5 * 0.4 * M * (D / 2) ** 2 * 400, rel=1e-13)


def test_front_is_the_edge_of_the_connected_pile():
    x, r, _, _ = block()
    L_i = 16 * D
    assert front_position(x, r, D, L_z=5 * D) == pytest.approx(L_i, rel=1e-14)
    r1 = np.append(r, 0.5 * D)
    # A grain ahead of the pile with a surface gap of d/2 (> d/4) is not part of it: the front stays.
    apart = np.vstack([x, [L_i + D, 0.5 * D, 0.5 * D]])
    assert front_position(apart, r1, D, L_z=5 * D) == pytest.approx(L_i, rel=1e-14)
    # A grain touching the pile's edge extends the front by one diameter.
    near = np.vstack([x, [L_i + 0.5 * D, 0.5 * D, 0.5 * D]])
    assert front_position(near, r1, D, L_z=5 * D) == pytest.approx(L_i + D, rel=1e-14)
    # Across the periodic z boundary (minimum image): a chain of two grains ahead, the second one
    # linked to the first only through z = 0 = L_z, is part of the pile.
    # (offset (0.57, 0, -0.76) d from the grain at z = d/2: distance 0.95 d)
    chain = np.vstack([near, [L_i + 1.07 * D, 0.5 * D, 5 * D - 0.26 * D]])
    r2 = np.append(r1, 0.5 * D)
    assert front_position(chain, r2, D, L_z=5 * D) == pytest.approx(L_i + 1.57 * D, rel=1e-14)
    assert front_position(chain, r2, D, L_z=None) == pytest.approx(L_i + D, rel=1e-14)


def test_surface_profile_of_a_block_is_its_height():
    x, r, _, _ = block()
    geo = CollapseGeometry(L_i=16 * D, H_i=8 * D, d=D)
    h = surface_profile(x, r, geo.bin_edges())
    assert h.size == 48  # L_x = 3 L_i in bins of width d
    np.testing.assert_allclose(h[:16], 8 * D, rtol=1e-14)
    assert np.all(h[16:] == 0.0)


def test_t95_of_an_exponential_front_matches_the_closed_form():
    # R(t) = R_inf (1 - exp(-t/tau)) recorded up to t_end: the final runout is R(t_end), so
    # 0.95 R(t_end) is reached at T = -tau ln(1 - 0.95 (1 - exp(-t_end/tau))).
    tau, t_end, L_i, R_inf = 0.2, 1.5, 0.016, 0.01
    t = np.linspace(0.0, t_end, 3001)
    x_f = L_i + R_inf * (1.0 - np.exp(-t / tau))
    exact = -tau * math.log(1.0 - 0.95 * (1.0 - math.exp(-t_end / tau)))
    # linear interpolation error <= dt^2 |R''| / (8 R') = dt^2 / (8 tau) ~ 3e-8 s
    assert t95(t, x_f, L_i) == pytest.approx(exact, abs=1e-7)
    # a front that never moves has no spreading time
    assert math.isnan(t95(t, np.full_like(t, L_i), L_i))


def test_recorder_rows_are_on_disk_before_close_and_plot(tmp_path):
    x, r, m, inertia = block()
    geo = CollapseGeometry(L_i=16 * D, H_i=8 * D, d=D, g=9.81)
    v, w = np.zeros_like(x), np.zeros_like(x)
    rec = TimeSeriesRecorder(tmp_path / "ts.csv", geo, extra_columns=("contacts",))
    dy = np.zeros_like(x)
    for n in range(3):
        dy[:, 1] = -0.25 * D * n  # the whole block sinks by n d/4
        rec.record(0.01 * n, x + dy, v, w, r, m, inertia, step=n, contacts=7.0)
    data = load_timeseries(tmp_path / "ts.csv")  # read while the recorder is still open
    assert data["step"].tolist() == [0, 1, 2]
    # t* = t sqrt(g/H_i); E_p/E_p0 = Y_g/Y_g0 = (H_i/2 - n d/4)/(H_i/2) = 1 - n/16
    np.testing.assert_allclose(data["t_star"], 0.01 * np.arange(3) * math.sqrt(9.81 / (8 * D)), rtol=1e-14)
    np.testing.assert_allclose(data["ep_star"], 1.0 - np.arange(3) / 16.0, rtol=1e-13)
    np.testing.assert_allclose(data["yg_star"], -np.arange(3) / 16.0, atol=1e-13)
    np.testing.assert_allclose(data["runout"], 0.0, atol=1e-14)
    assert data["contacts"].tolist() == [7.0] * 3
    pt, px, ph = load_profiles(rec.profile_path)
    assert ph.shape == (3, 48) and px[0] == pytest.approx(0.5 / 16)
    np.testing.assert_allclose(ph[2, :16], 1.0 - 0.5 / 8, rtol=1e-5)  # h/H_i after sinking d/2
    rec.close()
    png = plot_collapse(data, geo, tmp_path / "collapse.png", profiles=(pt, px, ph))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "kwargs, name",
    [({"L_i": 0.0}, "L_i"), ({"H_i": -1.0}, "H_i"), ({"d": float("nan")}, "d"), ({"g": 0.0}, "g")],
)
def test_bad_geometry_is_rejected_by_name(kwargs, name):
    args = {"L_i": 16 * D, "H_i": 8 * D, "d": D, **kwargs}
    with pytest.raises(ValueError, match=name):
        CollapseGeometry(**args)


def test_bad_series_is_rejected():
    with pytest.raises(ValueError, match="strictly increasing"):
        t95(np.array([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 3.0]), 1.0)
    with pytest.raises(ValueError, match="fraction"):
        t95(np.array([0.0, 1.0]), np.array([1.0, 2.0]), 1.0, fraction=1.5)
