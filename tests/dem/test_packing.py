"""Column preparation: reaches the requested φ_i, is reproducible, caches, refuses what it cannot do."""

import numpy as np
import pytest

from dem.contact import ContactModel
from dem.packing import Column, ColumnSpec, FixedGrains, floor_grains, prepare_column, solid_fraction
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain

D = 1e-3


def contact(mu=0.5, e=0.9, H=9 * D):
    # stiffness as in demos/dry_collapse.py: overlap 2e-4 d under the column weight
    return ContactModel(law="linear", stiffness_normal=2500 * 0.58 * 9.81 * H * D / 2e-4,
                        restitution=e, friction=mu)


def small(phi, rough):
    return ColumnSpec(length=12, aspect_ratio=0.75, depth=3, phi=phi, diameter=D, seed=1,
                      rough_floor=rough)


def smallest(phi, rough):
    # the smallest column the protocol prepares (L_i/d = 8, H_i/d = 6, L_z/d = 3), with its own stiffness
    # contact(H=SMALLEST_H): for the properties that do not depend on the size (reproducibility, the
    # unreachable target); measured 1.1 CPU-s to prepare at φ_i = 0.58 against 2.8 s for small()
    return ColumnSpec(length=8, aspect_ratio=0.75, depth=3, phi=phi, diameter=D, seed=1, rough_floor=rough)


SMALLEST_H = 6 * D


@pytest.fixture(scope="module")
def columns(tmp_path_factory):
    folder = tmp_path_factory.mktemp("columns")
    return {
        0.58: prepare_column(small(0.58, True), contact(), cache=folder),
        0.61: prepare_column(small(0.61, False), contact(), cache=folder),
    }, folder


@pytest.mark.parametrize("phi", [0.58, 0.61])
def test_column_reaches_the_target_solid_fraction(columns, phi):
    col = columns[0][phi]
    spec = col.spec
    # the requirement (issue 2, section 2): phi_i within +-0.01, measured >= 2 d from walls and surface
    assert abs(col.phi - phi) <= 0.01
    assert col.phi == pytest.approx(solid_fraction(col.state.x, col.state.radius,
                                                   spec.measurement_box(), spec.L_z), abs=1e-15)
    # grains inside the column: x in [0, L_i], tops at most H_i above the floor datum
    x, r = col.state.x, col.state.radius
    # (soft walls: the grains pressed against them overlap them by a small fraction of d)
    assert np.all(x[:, 0] - r >= -2e-3 * D) and np.all(x[:, 0] + r <= spec.L_i + 2e-3 * D)
    # exact, by the protocol's re-cut (dem/packing.py step 4): the relaxation after the cut lifted a
    # surface grain 9e-3 d (a neighbour rolling under it), far more than the elastic release of the
    # overfill (1-5e-4 d); such grains are cut too and the column relaxed again, so no allowance
    assert np.all(x[:, 1] + r <= spec.floor_height + spec.height)
    # a mechanically stable frictional packing has 4 < Z < 6 (isostatic limits, e.g. Silbert,
    # Soft Matter 6, 2918 (2010)); looser packings have fewer contacts
    assert 4.0 < col.coordination < 6.0


def test_looser_column_has_fewer_contacts(columns):
    cols = columns[0]
    assert cols[0.58].coordination < cols[0.61].coordination


def test_same_seed_same_column_and_same_trajectory():
    col = prepare_column(smallest(0.58, True), contact(H=SMALLEST_H), cache=False)
    again = prepare_column(col.spec, contact(H=SMALLEST_H), cache=False)
    np.testing.assert_array_equal(again.state.x, col.state.x)
    np.testing.assert_array_equal(again.state.radius, col.state.radius)
    assert again.phi == col.phi and again.history == col.history

    def run():
        spec = col.spec
        xf, rf = floor_grains(3 * spec.L_i, spec.L_z, D)
        st = ParticleState.from_arrays(np.vstack([xf, col.state.x]), np.concatenate([rf, col.state.radius]),
                                       np.concatenate([np.full(rf.size, 2.5e9), col.state.density]))
        dom = Domain.box([0, 0, 0], [3 * spec.L_i, 3 * spec.height, spec.L_z], periodic=(False, False, True))
        sim = Simulation(st, contact(H=SMALLEST_H), dom)
        fixed = FixedGrains(sim, np.arange(rf.size), np.array([0.0, -9.81, 0.0]))
        for _ in range(3):
            sim.step(100)
            fixed.hold()
        return st

    a, b = run(), run()
    assert np.abs(a.v).max() > 0.0  # the gate is gone: the column moved
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.v, b.v)
    np.testing.assert_array_equal(a.omega, b.omega)


def test_cache_returns_the_same_column(columns):
    col, folder = columns[0][0.61], columns[1]
    files = sorted(folder.glob("column_*.npz"))
    assert len(files) == 2
    cached = prepare_column(col.spec, contact(), cache=folder)
    assert cached.wall_time_s == 0.0  # loaded, not prepared
    np.testing.assert_array_equal(cached.state.x, col.state.x)
    back = Column.load(files[0])
    assert back.spec in (columns[0][0.58].spec, col.spec)


def test_unreachable_target_is_reported():
    # with mu_p = 0.05 a column at rest is much denser than 0.55 (frictionless ~0.64)
    with pytest.raises(RuntimeError, match=r"phi_i = 0.55 not reached.*reached \["):
        prepare_column(smallest(0.55, False), contact(mu=0.05, H=SMALLEST_H), cache=False,
                       options={"max_iterations": 1})


def test_bad_inputs_are_rejected_before_any_work():
    with pytest.raises(ValueError, match="contact must be"):
        prepare_column(small(0.58, False), None)
    with pytest.raises(ValueError, match="unknown options"):
        prepare_column(small(0.58, False), contact(), options={"mu_prepp": 1.0})
    with pytest.raises(ValueError, match=r"options\['e_prep'\] = 0.0 is out of range"):
        prepare_column(small(0.58, False), contact(), options={"e_prep": 0.0})


@pytest.mark.slow
def test_why_the_relaxation_lifts_surface_grains(monkeypatch):
    # docs/dem.md "Tops at most H_i, exactly": the first relaxation after the cut (what protocol v1
    # returned) against the deposited bed it came from; prints the numbers the docs quote
    import dem.packing as packing

    records = []
    settle = packing._settle

    def recording(sim, *args, **kwargs):
        settle(sim, *args, **kwargs)
        records.append((sim.state.x.copy(), sim.state.radius.copy(), sim.state.density.copy()))

    monkeypatch.setattr(packing, "_settle", recording)
    spec = small(0.58, True)
    col = prepare_column(spec, contact(), cache=False)
    assert len(records) >= 3     # deposition, relaxation, at least one re-cut relaxation
    (xd, rd, rhod), (xr, rr, _) = records[0], records[1]
    nf = int(np.sum(rhod > 1e3 * spec.density))         # the rough floor comes first
    top_h = spec.floor_height + spec.height
    keep = nf + np.flatnonzero(xd[nf:, 1] + rd[nf:] <= top_h)   # the cut of step 3
    x0, x1 = xd[keep], xr[nf:]
    rise, excess = x1[:, 1] - x0[:, 1], (x1[:, 1] + rr[nf:]).max() - top_h
    worst = int(np.argmax(x1[:, 1] + rr[nf:]))
    layer = np.floor((x0[:, 1] - spec.floor_height) / D)
    bins = [rise[layer == k].mean() / D for k in range(5)]
    print(f"\nfirst relaxation: highest top {excess / D:+.2e} d above H_i (the v1 result); that grain rose "
          f"{rise[worst] / D:.2e} d and moved {np.hypot(*(x1[worst, [0, 2]] - x0[worst, [0, 2]])) / D:.2e} d "
          f"sideways; largest rise {rise.max() / D:.2e} d; mean rise per d-layer of the lower 5 d: "
          + ", ".join(f"{b:.1e}" for b in bins) + f"; after the re-cut: highest top "
          f"{((col.state.x[:, 1] + col.state.radius).max() - top_h) / D:+.2e} d, phi_i "
          f"{solid_fraction(x1, rr[nf:], spec.measurement_box(), spec.L_z):.5f} -> {col.phi:.5f}")
    assert excess > 0.0 and np.all(col.state.x[:, 1] + col.state.radius <= top_h)
