"""Exact restart: Simulation.state_dict / load_state_dict and save / load continue a run bit for bit.

The scene is chaotic (a dense frictional column collapsing after its gate is removed), so any state the
restart missed (tangential springs, neighbour order, predicted velocities, the gate) shows up as a
difference that grows to a fraction of a grain: ParticleState.save/load, which keeps only positions,
velocities, spins, radii and densities, is the control that such a difference does appear.
"""

import numpy as np
import pytest

# submodule imports: tests/dem/ shadows the `dem` package name under pytest's default import mode
from dem.contact import ContactModel
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall

D = 1.0e-3
N_HALF = 10_000


def scene(friction=0.5):
    """320 grains stacked 8 × 10 × 4 behind a gate, dense and frictional, with drag and a force."""
    rng = np.random.default_rng(3)
    nx, ny, nz = 8, 10, 4
    sp = 1.02 * D
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    x = np.stack([(i.ravel() + 0.5) * sp, (j.ravel() + 0.5) * sp, (k.ravel() + 0.5) * 5.2 * D / nz], 1)
    x[:, :2] += rng.uniform(-0.01, 0.01, (len(x), 2)) * D
    r = 0.5 * D * rng.uniform(0.9, 1.0, len(x))
    st = ParticleState.from_arrays(x, r, 2500.0)
    gate = PlaneWall("gate", (nx * sp, 0, 0), (-1, 0, 0))
    dom = Domain.box([0, 0, 0], [4 * nx * sp, 1.5 * ny * sp, 5.2 * D], periodic=(False, False, True),
                     extra_walls=[gate])
    cm = ContactModel(stiffness_normal=2000.0, restitution=0.5, friction=friction)
    sim = Simulation(st, cm, dom, gravity=(0, -9.81, 0))
    # external inputs are part of the state too: a weak drag towards a moving fluid, a push on grain 0
    sim.set_external(drag_coefficient=1e-4 * st.mass / 1e-3, drag_velocity=(1e-3, 0.0, 0.0))
    force = np.zeros((st.n, 3))
    force[0] = (2e-5, 0.0, 0.0)
    sim.set_external(force=force)
    return sim


# the run: 10,000 steps closed, the gate removed, 2 × 5,000 steps of collapse (20,000 steps in all)
SCHEDULE = (("step", N_HALF), ("remove gate", None), ("step", N_HALF // 2), ("step", N_HALF // 2))
# where the restarts happen: with the gate removal still pending (the simulation has not seen it yet),
# and in the middle of the collapse (the forces, predicted velocities and springs of the last step matter)
PENDING_GATE, MID_COLLAPSE = 2, 3


def run(sim, start=0, stop=None):
    for what, n in SCHEDULE[start:stop]:
        if what == "step":
            sim.step(n)
        else:
            sim.remove_wall("gate")
    return sim


@pytest.fixture(scope="module")
def uninterrupted():
    return run(scene())


def assert_same_run(a, b):
    for name in ("x", "v", "omega"):
        np.testing.assert_array_equal(getattr(a.state, name), getattr(b.state, name))
    assert (a.time, a.n_steps, a.n_rebuilds) == (b.time, b.n_steps, b.n_rebuilds)
    fa, fb = a.wall_forces(mean=True), b.wall_forces(mean=True)
    assert fa.keys() == fb.keys()
    for name in fa:
        np.testing.assert_array_equal(fa[name], fb[name])


@pytest.mark.parametrize("at", [PENDING_GATE, MID_COLLAPSE])
def test_save_load_is_an_exact_restart(uninterrupted, tmp_path, at):
    ref = uninterrupted
    x0 = scene().state.x
    # the column did collapse: the front moved by more than a diameter after the gate went
    assert (ref.state.x[:, 0] + ref.state.radius).max() > x0[:, 0].max() + 1.5 * D
    path = run(scene(), 0, at).save(tmp_path / "checkpoint")
    assert path.name == "checkpoint.npz" and not list(tmp_path.glob("*.tmp"))
    back = Simulation.load(path)    # a new Simulation, its own contact law, domain and state
    assert not back.domain.wall("gate").active
    run(back, at)
    # bit-identical (the requirement is 1e-12 d)
    assert_same_run(ref, back)


@pytest.mark.parametrize("at", [PENDING_GATE, MID_COLLAPSE])
def test_load_state_dict_into_a_new_simulation_of_the_same_scene(uninterrupted, at):
    d = run(scene(), 0, at).state_dict()
    for key, value in d.items():   # npz-storable: arrays, floats, ints, strings only
        assert isinstance(value, np.ndarray | float | int | str), key
    fresh = scene()                 # built from scratch, gate still active
    fresh.load_state_dict(d)
    assert not fresh.domain.wall("gate").active
    run(fresh, at)
    assert_same_run(uninterrupted, fresh)


def test_a_different_call_boundary_is_not_the_same_run(uninterrupted):
    # bit-identity needs the same step() call boundaries as the uninterrupted run: a call boundary moves
    # the last bit (the half kicks either side of it are compiled in two kernels), which the collapse
    # amplifies. A driver checkpoints at a call boundary both runs share (e.g. a fluid step).
    sim = run(scene(), 0, PENDING_GATE)
    for n in (1, N_HALF - 1):
        sim.step(n)
    assert np.abs(sim.state.x - uninterrupted.state.x).max() > 1e-6 * D


def test_particle_state_save_load_is_not_an_exact_restart(uninterrupted, tmp_path):
    # positions, velocities and spins alone: the tangential springs and the neighbour order are lost
    sim = run(scene(), 0, MID_COLLAPSE)
    path = sim.state.save(tmp_path / "state")
    again = Simulation(ParticleState.load(path), sim.contact, sim.domain, gravity=(0, -9.81, 0))
    again.set_external(drag_coefficient=1e-4 * again.state.mass / 1e-3, drag_velocity=(1e-3, 0.0, 0.0))
    force = np.zeros((again.n_particles, 3))
    force[0] = (2e-5, 0.0, 0.0)
    again.set_external(force=force)
    run(again, MID_COLLAPSE)
    diff = np.abs(again.state.x - uninterrupted.state.x).max()
    # measured 0.23 r here after 5,000 steps (3.5 r in issue 10's scene): not an exact restart
    assert diff > 1e-3 * D


def test_incompatible_state_dicts_are_refused(tmp_path):
    d = scene().state_dict()
    other = scene(friction=0.3)
    with pytest.raises(ValueError, match=r"another contact law: fields \['friction'\] differ"):
        other.load_state_dict(d)
    bad = dict(d, format="something/9")
    with pytest.raises(ValueError, match=r"format 'something/9' is not supported"):
        scene().load_state_dict(bad)
    path = tmp_path / "broken.npz"
    path.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ValueError, match=r"broken.npz is not a readable Simulation checkpoint"):
        Simulation.load(path)
    with pytest.raises(FileNotFoundError, match=r"no Simulation checkpoint at"):
        Simulation.load(tmp_path / "missing.npz")


def test_save_is_atomic(tmp_path, monkeypatch):
    sim = scene()
    path = sim.save(tmp_path / "run.npz")
    before = path.read_bytes()
    sim.step(10)

    def broken_savez(f, **arrays):
        f.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        sim.save(path)
    assert path.read_bytes() == before           # the old checkpoint is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]   # no temporary left
