"""Stability of the explicit step for damped contacts, its up-front check, and the energy guard.

- The bound (dem/stability.py) is Jury's criterion for the 3 × 3 map of one velocity-Verlet step of a
  damped contact (dashpot on the predicted velocity): checked against the map's eigenvalues, against its
  classical limits (undamped Ω < 2, pure dashpot γ Δt < 1; Hairer, Lubich & Wanner, Geometric Numerical
  Integration, 2006, §I.1) and against the kernel itself (a grain resting on the floor, 3 % on either
  side of the bound: the perturbation decays or grows by e^±20).
- Issue 10 §3: with e = 1e-6 at the default dt_safety a settled bed gained 10^12 in kinetic energy,
  silently. That pair is now refused up front; a pair the binary bound admits but the bed does not
  (it needs a time step ≈ 2.6 times shorter, measured) stops with SimulationUnstable.
"""

import math

import numpy as np
import pytest

# submodule imports: tests/dem/ shadows the `dem` package name under pytest's default import mode
from dem.contact import ContactModel, restitution_damping_factor
from dem.simulation import Simulation, SimulationUnstable
from dem.stability import NORMAL_THETA, TANGENTIAL_THETA, max_stable_omega_dt, mode_is_stable
from dem.state import ParticleState
from dem.walls import Domain

D = 1.0e-3
RHO = 2500.0
G = 9.81


def step_map(omega_dt, zeta, theta):
    """One step on (x, Δt v, Δt² a) for m ẍ = −k x − c ẋ, as dem/integrate.py does it."""
    a = omega_dt**2
    s = 2.0 * zeta * omega_dt
    return np.array([[1.0, 1.0, theta],
                     [-a / 2, 1 - (a + s) / 2, (1 - a * theta - s) / 2],
                     [-a, -a - s, -a * theta - s]])


def test_jury_conditions_match_the_eigenvalues_of_the_step_map():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(4000):
        om, zeta = rng.uniform(0.0, 2.2), rng.uniform(0.0, 2.0)
        theta = rng.choice([NORMAL_THETA, TANGENTIAL_THETA])
        rho = np.abs(np.linalg.eigvals(step_map(om, zeta, theta))).max()
        if abs(rho - 1.0) < 1e-9:
            continue
        assert mode_is_stable(om, zeta, theta) == (rho < 1.0), (om, zeta, theta, rho)
        checked += 1
    assert checked > 3900


def test_classical_limits():
    # undamped: Verlet's ω Δt < 2; the tangential spring, advanced with the predicted velocity, √2
    assert max_stable_omega_dt(0.0, NORMAL_THETA) == pytest.approx(2.0, rel=1e-12)
    assert max_stable_omega_dt(0.0, TANGENTIAL_THETA) == pytest.approx(math.sqrt(2.0), rel=1e-12)
    # a pure dashpot (ζ → ∞, so Ω → 0): γ Δt = 2 ζ Ω < 1
    for theta in (NORMAL_THETA, TANGENTIAL_THETA):
        assert 2e4 * max_stable_omega_dt(1e4, theta) == pytest.approx(1.0, rel=1e-4)


def test_linear_law_bound_in_units_of_the_contact_time():
    # t_c/Δt needed by the binary contact (docs/dem.md table): the tangential mode (ζ_t = √3.5 α/2) binds
    m = RHO * math.pi / 6 * D**3
    for e, normal, tangential in ((1.0, 1.57, 2.22), (0.9, 1.68, 2.43), (0.5, 2.44, 3.92), (0.3, 3.27, 5.53),
                                  (0.1, 5.32, 9.42), (0.01, 9.99, 18.09), (1e-3, 14.79, 26.92),
                                  (1e-6, 29.34, 53.57)):
        c = ContactModel(restitution=e, friction=0.5, stiffness_normal=1e3)
        t_c = c.contact_time(m / 2, D / 4)
        n_mode, t_mode = c.contact_modes(m / 2, D / 4)
        assert t_c / n_mode.max_time_step() == pytest.approx(normal, abs=0.01)
        assert t_c / t_mode.max_time_step() == pytest.approx(tangential, abs=0.01)
        assert c.stable_time_step(m / 2, D / 4) == t_mode.max_time_step()
        alpha = restitution_damping_factor(e)
        assert t_mode.zeta == pytest.approx(math.sqrt(3.5) * alpha / 2, rel=1e-12)
    # frictionless: no tangential mode
    assert len(ContactModel(restitution=0.5, friction=0.0, stiffness_normal=1e3).contact_modes(m, D)) == 1


def test_hertz_law_bound():
    # linearised at the overlap δ_max of an impact at v_ref: ω_n t_c = 2.943 √(15/8) = 4.03 for any
    # material (S_n = 2 E* √(R* δ_max) and δ_max^{5/2} = 15 m* v²/(16 E* √R*))
    m = RHO * math.pi / 6 * D**3
    for e, needed in ((0.9, 5.25), (1e-6, 23.77)):
        c = ContactModel(law="hertz", restitution=e, friction=0.5, young_modulus=1e8, poisson_ratio=0.3)
        t_c = c.contact_time(m / 2, D / 4)
        normal, tangential = c.contact_modes(m / 2, D / 4)
        assert normal.omega * t_c == pytest.approx(2.0 * 1.4716 * math.sqrt(15 / 8), rel=1e-4)
        # tangential: S_t/S_n = 2(1 − ν)/(2 − ν), mass 2/7 m*
        assert (tangential.omega / normal.omega) ** 2 == pytest.approx(3.5 * 1.4 / 1.7, rel=1e-12)
        assert t_c / c.stable_time_step(m / 2, D / 4) == pytest.approx(needed, abs=0.01)


def resting_grain(e, mu, v0):
    """One grain at rest on the floor (wall contact, m* = m), perturbed by v0."""
    r = 0.5 * D
    c = ContactModel(restitution=e, friction=mu, stiffness_normal=1e3)
    m = RHO * 4 / 3 * math.pi * r**3
    delta = m * G / 1e3
    st = ParticleState.from_arrays(np.array([[5 * r, r - delta, 5 * r]]), r, RHO, v=np.array([v0]))
    sim = Simulation(st, c, Domain.box([0, 0, 0], [10 * r, 10 * r, 10 * r]), gravity=(0, -G, 0))
    return sim, m, r - delta


def window_max(sim, n, value):
    """max |value(sim)| over n single steps."""
    out = 0.0
    for _ in range(n):
        sim.step(1)
        out = max(out, abs(value(sim)))
    return out


# the perturbation grows (until the contact opens, at the static overlap: a factor ~1e5 here) or decays
# to the round-off of the position; 3 % from the bound the map's spectral radius is 1 ± 0.05
@pytest.mark.parametrize("factor, grows", [(0.97, False), (1.03, True)])
def test_kernel_follows_the_bound_normal_mode(factor, grows):
    e = 0.01   # ζ_n = 0.83: Ω_max = 0.558
    sim, m, y_eq = resting_grain(e, 0.0, (0.0, 1e-9, 0.0))
    (mode,) = sim.contact.contact_modes(m, wall=True)
    # white box: set Δt past the check (which uses the stiffer particle-particle pair, m* = m/2)
    sim._dt = factor * mode.max_time_step()
    first = window_max(sim, 20, lambda s: s.state.x[0, 1] - y_eq)
    sim.step(500)
    last = window_max(sim, 100, lambda s: s.state.x[0, 1] - y_eq)
    assert (last > 1e4 * first) if grows else (last < 1e-4 * first)


@pytest.mark.parametrize("factor, grows", [(0.97, False), (1.03, True)])
def test_kernel_follows_the_bound_tangential_mode(factor, grows):
    e = 0.3    # ζ_t = 0.67: Ω_t,max = 0.609, the normal mode (Ω_n,max = 1.03) stays stable
    sim, m, _ = resting_grain(e, 10.0, (1e-9, 0.0, 0.0))
    normal, tangential = sim.contact.contact_modes(m, wall=True)
    sim._dt = factor * tangential.max_time_step()
    assert normal.stable(sim.dt)
    first = window_max(sim, 20, lambda s: s.contact_forces()[0, 0])
    sim.step(500)
    last = window_max(sim, 100, lambda s: s.contact_forces()[0, 0])
    assert (last > 1e4 * first) if grows else (last < 1e-4 * first)


@pytest.fixture(scope="module")
def settled_bed():
    """224 grains (d = 1 mm ± 5 %) settled into a 6.5 mm bed, periodic in z, walls on x and y."""
    rng = np.random.default_rng(0)
    nx, ny, nz = 8, 7, 4
    sp = 1.1 * D
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    x = np.stack([(i.ravel() + 0.5) * sp, (j.ravel() + 0.5) * sp, (k.ravel() + 0.5) * sp], 1)
    x += rng.uniform(-0.02, 0.02, x.shape) * D
    r = 0.5 * D * rng.uniform(0.95, 1.05, len(x))
    st = ParticleState.from_arrays(x, r, RHO)
    box = (nx * sp, 3 * ny * sp, nz * sp)
    sim = Simulation(st, bed_contact(0.5), bed_domain(box), gravity=(0, -G, 0))
    sim.set_external(drag_coefficient=st.mass * G / (0.3 * math.sqrt(G * D)), drag_velocity=np.zeros(3))
    while sim.time < 0.05 or sim.kinetic_energy() > 1e-9 * st.mass.sum() * G * D:
        sim.step(2000)
    sim.clear_external()
    sim.step(5000)
    return st.x.copy(), st.radius.copy(), box


def bed_contact(e):
    # stiffness as in the demos: an overlap of 2e-4 d under the weight of a 5 mm column
    return ContactModel(stiffness_normal=RHO * 0.6 * G * 5e-3 * D / 2e-4, restitution=e, friction=0.5)


def bed_domain(box):
    return Domain.box([0, 0, 0], box, periodic=(False, False, True))


def bed(settled_bed, e, **kw):
    x, r, box = settled_bed
    st = ParticleState.from_arrays(x, r, RHO)
    return Simulation(st, bed_contact(e), bed_domain(box), gravity=(0, -G, 0), **kw)


def test_issue_case_is_refused_up_front(settled_bed):
    # e = 1e-6 at the default dt_safety = 20: t_c = 14.2/ω, so ω Δt = 0.71 for the tangential mode
    # with ζ_t = 1.82, whose bound is 0.26
    with pytest.raises(ValueError, match=r"restitution e = 1e-06 with dt = .* s is outside the stable range "
                                         r"of the explicit contact step: the tangential, particle-particle "
                                         r"mode \(omega dt = 0.708.*zeta = 1.824\) is stable only for omega "
                                         r"dt < 0.2645 .* allowed: dt <= .* s \(dt_safety >= 53.57\), "
                                         r"or e >= "):
        bed(settled_bed, 1e-6)
    # the time-step setter applies the same check (e = 0.3: the bound t_c/5.53 is below t_c/5)
    sim = bed(settled_bed, 0.3)
    dt = sim.dt
    bound = sim.contact.stable_time_step(0.5 * float(sim.state.mass.min()))
    with pytest.raises(ValueError, match=r"outside the stable range .* allowed: dt <= "):
        sim.dt = 1.01 * bound
    assert sim.dt == dt
    sim.dt = 0.99 * bound


@pytest.mark.parametrize("e, dt_safety", [(0.02, 20.0), (1e-6, 60.0)])
def test_energy_guard_stops_a_bed_the_binary_bound_admits(settled_bed, e, dt_safety):
    # the binary contact is stable here, the bed (needs a 2.6 times shorter step) is not; without
    # the guard grains fly to the lid, 23.1 mm above the floor of a 6.5 mm bed (slow test below)
    sim = bed(settled_bed, e, dt_safety=dt_safety)
    top0 = (sim.state.x[:, 1] + sim.state.radius).max()
    with pytest.raises(SimulationUnstable, match=r"energy gain: E_k \+ E_rot = .* J exceeds E_ref \+ W"):
        sim.step(20_000)
    assert sim.n_steps < 1000
    # stopped early: the bed has not been thrown apart yet
    assert (sim.state.x[:, 1] + sim.state.radius).max() < top0 + 0.5 * D


@pytest.mark.parametrize("e", [0.9, 0.3])
def test_energy_guard_is_quiet_on_a_bed_at_rest(settled_bed, e):
    sim = bed(settled_bed, e)
    top0 = (sim.state.x[:, 1] + sim.state.radius).max()
    for _ in range(4):
        sim.step(5000)
    # restarted with zero tangential springs the surface re-settles by up to ~1e-2 d (measured 1.4e-2 d);
    # the unstable beds of the test above throw grains by more than 5 d
    assert abs((sim.state.x[:, 1] + sim.state.radius).max() - top0) < 5e-2 * D
    assert sim.kinetic_energy() < 1e-6 * float(sim.state.mass.sum()) * G * D


def test_energy_guard_is_quiet_on_a_collapse(settled_bed):
    # the bed, a gate at x = 3 mm removed: a collapse with e = 0.9; W (gravity) pays for E_k
    x, r, box = settled_bed
    keep = x[:, 0] + r <= 3.5 * D
    st = ParticleState.from_arrays(x[keep], r[keep], RHO)
    dom = Domain.box([0, 0, 0], (3 * box[0], box[1], box[2]), periodic=(False, False, True))
    sim = Simulation(st, bed_contact(0.9), dom, gravity=(0, -G, 0))
    for _ in range(10):
        sim.step(2000)
    # it collapsed (spheres without rolling resistance keep rolling on a flat floor, so no rest)
    assert (st.x[:, 0] + st.radius).max() > 4.5 * D
    assert sim.kinetic_energy() > 1e-3 * float(st.mass.sum()) * G * D


def bed_is_stable(settled_bed, e, dt):
    """20,000 steps at dt: no SimulationUnstable, back at rest and the surface where it was."""
    sim = bed(settled_bed, e, dt=dt)
    top0 = (sim.state.x[:, 1] + sim.state.radius).max()
    try:
        sim.step(20_000)
    except SimulationUnstable:
        return False
    weight = float(sim.state.mass.sum()) * G * D
    top = (sim.state.x[:, 1] + sim.state.radius).max()
    return sim.kinetic_energy() + sim.rotational_energy() < 1e-5 * weight and abs(top - top0) < 5e-2 * D


@pytest.mark.slow
@pytest.mark.parametrize("e", [0.3, 0.1, 0.01, 1e-6])
def test_a_settled_bed_needs_a_shorter_step_than_one_contact(settled_bed, e):
    # the factor k such that the bed is stable for dt < dt_binary / k (bisection), printed for docs/dem.md
    sim = bed(settled_bed, 0.9)
    m = float(sim.state.mass.min())
    dt_binary = bed_contact(e).stable_time_step(0.5 * m)
    assert not bed_is_stable(settled_bed, e, dt_binary / 1.05)
    lo, hi = 1.05, 3.0
    assert bed_is_stable(settled_bed, e, dt_binary / hi)
    for _ in range(7):
        mid = math.sqrt(lo * hi)
        if bed_is_stable(settled_bed, e, dt_binary / mid):
            hi = mid
        else:
            lo = mid
    t_c = bed_contact(e).contact_time(0.5 * m, D / 4)
    print(f"\ne = {e:g}: binary bound t_c/dt = {t_c / dt_binary:.2f}; the bed is stable for "
          f"dt < dt_binary/k, "
          f"k in [{lo:.2f}, {hi:.2f}] (t_c/dt >= {t_c / dt_binary * hi:.1f})")


@pytest.mark.slow
@pytest.mark.parametrize("e, dt_safety", [(0.02, 20.0), (1e-6, 80.0)])
def test_without_the_guard_the_bed_is_thrown_apart(settled_bed, e, dt_safety):
    # what the guard prevents (issue 10 §3: grains thrown from a 5 mm bed to 17 mm), printed for docs/dem.md
    sim = bed(settled_bed, e, dt_safety=dt_safety, energy_guard=False)
    top0 = (sim.state.x[:, 1] + sim.state.radius).max()
    top = top0
    for _ in range(20):
        sim.step(1000)
        top = max(top, (sim.state.x[:, 1] + sim.state.radius).max())
    print(f"\ne = {e:g}, dt_safety = {dt_safety:g}, no guard: bed top {top0 * 1e3:.2f} mm, highest grain top "
          f"{top * 1e3:.1f} mm")
    assert top > top0 + 3 * D
    with pytest.raises(SimulationUnstable, match="energy gain"):
        bed(settled_bed, e, dt_safety=dt_safety).step(20_000)


@pytest.mark.slow
@pytest.mark.parametrize("e, dt_safety", [(0.1, 20.0), (0.05, 20.0), (1e-6, 110.0)])
def test_a_mild_instability_inside_the_bed_bound_is_not_caught(settled_bed, e, dt_safety):
    # a known gap, printed for docs/dem.md: the jitter compacts the bed and pays its own energy
    sim = bed(settled_bed, e, dt_safety=dt_safety)
    top0 = (sim.state.x[:, 1] + sim.state.radius).max()
    sim.step(20_000)
    drop = top0 - (sim.state.x[:, 1] + sim.state.radius).max()
    print(f"\ne = {e:g}, dt_safety = {dt_safety:g}: not flagged, the bed top dropped by {drop / D:.2f} d")
    assert drop > 0.1 * D
