"""Every bad input is refused before any step, with a message naming the parameter, its value and
the allowed range; unstable runs stop with SimulationUnstable."""

import numpy as np
import pytest

# submodule imports: tests/dem/ shadows the `dem` package name under pytest's default import mode
from dem.contact import ContactModel
from dem.simulation import Simulation, SimulationUnstable
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall

R = 1.0e-3


def _ok(**over):
    x = over.pop("x", np.array([[5e-3, 5e-3, 5e-3], [8e-3, 5e-3, 5e-3]]))
    radius = over.pop("radius", R)
    st = ParticleState(x.copy(), np.zeros_like(x), np.zeros_like(x),
                       np.broadcast_to(np.asarray(radius, float), (len(x),)).copy(),
                       np.full(len(x), 2500.0))
    cm = over.pop("contact", ContactModel(restitution=0.5, friction=0.5, stiffness_normal=1e4))
    dom = over.pop("domain", Domain.box([0, 0, 0], [10e-3, 10e-3, 10e-3]))
    return st, cm, dom, over


@pytest.mark.parametrize("radius", [0.0, -1e-3])
def test_radius_not_positive(radius):
    with pytest.raises(ValueError, match=r"radius\[0\] = .* allowed range: 0 < radius"):
        ParticleState.from_arrays(np.zeros((1, 3)), radius, 2500.0)
    st, cm, dom, kw = _ok(radius=np.array([radius, R]))
    with pytest.raises(ValueError, match=r"radius\[0\] = .* allowed range: 0 < radius"):
        Simulation(st, cm, dom, **kw)


@pytest.mark.parametrize("e", [0.0, -0.2, 1.01, float("nan")])
def test_restitution_outside_range(e):
    with pytest.raises(ValueError, match=r"restitution e = .* allowed range: 0 < e <= 1"):
        ContactModel(restitution=e, friction=0.5, stiffness_normal=1e4)


def test_friction_negative():
    with pytest.raises(ValueError, match=r"friction mu_p = -0.1 .* allowed range: mu_p >= 0"):
        ContactModel(restitution=0.5, friction=-0.1, stiffness_normal=1e4)


def test_stiffness_and_moduli():
    with pytest.raises(ValueError, match=r"stiffness_normal k_n = -1.0 .* 0 < k_n"):
        ContactModel(restitution=0.5, friction=0.5, stiffness_normal=-1.0)
    with pytest.raises(ValueError, match=r"young_modulus E = None .* 0 < E"):
        ContactModel(law="hertz", restitution=0.5, friction=0.5, poisson_ratio=0.3)
    with pytest.raises(ValueError, match=r"poisson_ratio nu = 0.7 .* -1 < nu <= 0.5"):
        ContactModel(law="hertz", restitution=0.5, friction=0.5, young_modulus=1e9,
                     poisson_ratio=0.7)
    with pytest.raises(ValueError, match=r"law = 'hooke' .* 'linear' or 'hertz'"):
        ContactModel(law="hooke", restitution=0.5, friction=0.5, stiffness_normal=1.0)


def test_time_step_above_limit():
    st, cm, dom, kw = _ok()
    t_c = cm.contact_time(0.5 * st.mass[0], 0.5 * R)
    sim = Simulation(st.copy(), cm, dom, dt=0.2 * t_c)      # exactly t_c/5: accepted
    assert sim.dt == pytest.approx(t_c / 5)
    with pytest.raises(ValueError, match=r"dt = .* exceeds .* allowed range: 0 < dt <= t_c/5 = "):
        Simulation(st, cm, dom, dt=0.21 * t_c)
    with pytest.raises(ValueError, match=r"dt = -1e-06 s is invalid; allowed range: 0 < dt"):
        Simulation(st, cm, dom, dt=-1e-6)
    with pytest.raises(ValueError, match=r"dt_safety = 4.0 .* allowed range: dt_safety >= 5"):
        Simulation(st, cm, dom, dt_safety=4.0)


def test_default_time_step_is_tc_over_20():
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom)
    # particle–particle pair of the lightest particles: m* = m/2
    assert sim.dt == pytest.approx(cm.contact_time(0.5 * st.mass[0], 0.5 * R) / 20, rel=1e-14)


def test_particle_outside_domain():
    st, cm, dom, kw = _ok(x=np.array([[5e-3, 5e-3, 5e-3], [5e-3, 12e-3, 5e-3]]))
    with pytest.raises(ValueError, match=r"particle 1 is outside the domain: x\[1, 1\] \(y\) = 0.012 "
                                         r"m; allowed range: 0 <= y <= 0.01"):
        Simulation(st, cm, dom)
    gate = PlaneWall("gate", point=(6e-3, 0, 0), normal=(-1, 0, 0))
    dom = Domain.box([0, 0, 0], [10e-3, 10e-3, 10e-3], extra_walls=[gate])
    st, cm, _, kw = _ok()
    with pytest.raises(ValueError, match=r"particle 1 is outside the domain, behind wall 'gate'"):
        Simulation(st, cm, dom)


def test_initial_overlap_above_5_percent():
    d = 2 * R
    ok = np.array([[5e-3, 5e-3, 5e-3], [5e-3 + 0.96 * d, 5e-3, 5e-3]])   # 4 % overlap
    st, cm, dom, kw = _ok(x=ok)
    Simulation(st, cm, dom)
    bad = np.array([[5e-3, 5e-3, 5e-3], [5e-3 + 0.94 * d, 5e-3, 5e-3]])  # 6 %
    st, cm, dom, kw = _ok(x=bad)
    with pytest.raises(ValueError, match=r"initial overlap of particles 0 and 1 is 6 % of the "
                                         r"smaller diameter; allowed range: <= 5 %"):
        Simulation(st, cm, dom)
    wall = np.array([[5e-3, 0.88 * R, 5e-3]])    # 6 % of the diameter into the floor
    st, cm, dom, kw = _ok(x=wall)
    with pytest.raises(ValueError, match=r"initial overlap of particle 0 with wall 'y-' is 6 % of "
                                         r"its diameter; allowed range: <= 5 %"):
        Simulation(st, cm, dom)


def test_wall_on_periodic_axis():
    with pytest.raises(ValueError, match=r"wall 'z-' has normal .* periodic axis z; allowed: walls "
                                         r"only on non-periodic axes"):
        Domain([0, 0, 0], [1, 1, 1], periodic=(False, False, True),
               walls=[PlaneWall("z-", (0, 0, 0), (0, 0, 1))])
    dom = Domain.box([0, 0, 0], [1, 1, 1], periodic=(False, False, True))
    assert [w.name for w in dom.walls] == ["x-", "x+", "y-", "y+"]
    dom.walls.append(PlaneWall("tilted", (0, 0, 0), (0, 1, 1)))
    st, cm, _, kw = _ok()
    with pytest.raises(ValueError, match=r"wall 'tilted' has normal .* periodic axis z"):
        Simulation(st, cm, dom)


def test_periodic_length_too_short():
    dom = Domain.box([0, 0, 0], [10e-3, 10e-3, 3e-3], periodic=(False, False, True))
    st, cm, _, kw = _ok(x=np.array([[3e-3, 5e-3, 1.5e-3], [7e-3, 5e-3, 1.5e-3]]))
    with pytest.raises(ValueError, match=r"periodic length along z = 0.003 m is too short; allowed "
                                         r"range: >= 2 \(2 r_max \+ skin\)"):
        Simulation(st, cm, dom)


def test_unstable_run_stops_with_message():
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom, gravity=(0, 0, 0))
    sim.set_external(force=np.array([[1e3, 0, 0], [0, 0, 0]]))    # absurd force on particle 0
    with pytest.raises(SimulationUnstable, match=r"particle 0 runs away"):
        sim.step(1000)
    assert 0 < sim.n_steps < 1000
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom, gravity=(0, 0, 0))
    st.v[1, 2] = np.nan
    with pytest.raises(SimulationUnstable, match=r"non-finite"):
        sim.step(10)


def test_state_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    st = ParticleState.from_arrays(rng.random((7, 3)), 0.1 + rng.random(7), 1000 + rng.random(7),
                                   v=rng.standard_normal((7, 3)), omega=rng.standard_normal((7, 3)))
    path = st.save(tmp_path / "column")
    back = ParticleState.load(path)
    for name in ("x", "v", "omega", "radius", "density"):
        np.testing.assert_array_equal(getattr(back, name), getattr(st, name))
    np.testing.assert_array_equal(back.mass, 4 / 3 * np.pi * st.radius**3 * st.density)
    np.testing.assert_array_equal(back.inertia, 0.4 * back.mass * st.radius**2)


def test_time_step_setter_validated():
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom)
    t_c = sim.contact_time_min
    sim.dt = t_c / 10
    assert sim.dt == t_c / 10
    with pytest.raises(ValueError, match=r"dt = .* exceeds .* allowed range: 0 < dt <= t_c/5"):
        sim.dt = t_c / 4
    assert sim.dt == t_c / 10


# ---- API hygiene (issue 10 §6): each weak spot it lists, refused or accepted as it should be

def test_radius_array_of_the_wrong_length():
    x = np.array([[2e-3 * k, 5e-3, 5e-3] for k in range(1, 5)])
    with pytest.raises(ValueError, match=r"radius has length 3; expected a scalar or length N = 4"):
        ParticleState.from_arrays(x, np.full(3, R), 2500.0)
    with pytest.raises(ValueError, match=r"density has length 5; expected a scalar or length N = 4"):
        ParticleState.from_arrays(x, R, np.full(5, 2500.0))
    # a state built by hand reaches the Simulation: the same message, before any work
    st = ParticleState(x.copy(), np.zeros_like(x), np.zeros_like(x), np.full(3, R), np.full(4, 2500.0))
    cm = ContactModel(restitution=0.5, friction=0.5, stiffness_normal=1e4)
    with pytest.raises(ValueError, match=r"state.radius has length 3; expected length N = 4"):
        Simulation(st, cm, Domain.box([0, 0, 0], [10e-3, 10e-3, 10e-3]))


def test_any_real_number_type_is_accepted_bool_and_str_are_not():
    st, cm, dom, kw = _ok()
    sim = Simulation(st.copy(), cm, dom, dt=np.float32(1e-6), dt_safety=np.int64(20))
    assert sim.dt == float(np.float32(1e-6))
    sim.dt = np.float64(2e-6)
    assert ContactModel(restitution=np.float32(0.5), friction=np.int32(0),
                        stiffness_normal=np.float16(1e4)).restitution == 0.5
    with pytest.raises(TypeError, match=r"dt \[s\] = '1e-6' \(str\) is not a real number; allowed: a real "
                                        r"number with 0 < dt <= t_c/5"):
        Simulation(st.copy(), cm, dom, dt="1e-6")
    with pytest.raises(TypeError, match=r"dt \[s\] = True \(bool\) is not a real number"):
        sim.dt = True
    with pytest.raises(TypeError, match=r"restitution e = True \(bool\) is not a real number"):
        ContactModel(restitution=True, friction=0.5, stiffness_normal=1e4)
    with pytest.raises(TypeError, match=r"stiffness_normal k_n \[N/m\] = '1e4' \(str\) is not a real number"):
        ContactModel(restitution=0.5, friction=0.5, stiffness_normal="1e4")
    with pytest.raises(TypeError, match=r"dt_safety = '20' \(str\) is not a real number"):
        Simulation(st.copy(), cm, dom, dt_safety="20")


def test_step_count_must_be_an_integer():
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom)
    for bad in (2.7, "10", True, 3.0, None):
        with pytest.raises(TypeError, match=r"n = .* is not a number of steps; allowed: an integer n >= 0"):
            sim.step(bad)
    assert sim.n_steps == 0
    with pytest.raises(ValueError, match=r"n = -1 steps is invalid; allowed range: n >= 0"):
        sim.step(-1)
    sim.step(np.int64(3))
    sim.step(np.uint8(2))
    assert sim.n_steps == 5


def test_an_edit_of_the_positions_is_checked_like_an_initial_state():
    d = 2 * R
    st, cm, dom, kw = _ok()
    sim = Simulation(st, cm, dom, gravity=(0, 0, 0))
    sim.step(10)
    # issue 10: a 95 % overlap made by editing state.x after construction was not rechecked
    st.x[1] = st.x[0] + (0.05 * d, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"overlap after an edit of state.x of particles 0 and 1 is 95 % of "
                                         r"the smaller diameter; allowed range: <= 5 %"):
        sim.step(10)
    assert sim.n_steps == 10
    with pytest.raises(ValueError, match=r"95 %"):   # still pending until fixed
        sim.step(10)
    st.x[1] = st.x[0] + (0.97 * d, 0.0, 0.0)         # 3 %: allowed, as at construction
    sim.step(10)
    assert sim.n_steps == 20
    st.x[0, 1] = 12e-3
    with pytest.raises(ValueError, match=r"particle 0 is outside the domain: x\[0, 1\] \(y\) = 0.012 m"):
        sim.step(1)
    st.x[0, 1] = 0.88 * R                             # 6 % of the diameter into the floor: refused
    with pytest.raises(ValueError, match=r"overlap after an edit of state.x of particle 0 with wall 'y-' "
                                         r"is 6 % of its diameter"):
        sim.step(1)
    st.x[0, 1] = 5e-3
    sim.step(1)


def test_an_edit_across_a_periodic_boundary_is_wrapped():
    dom = Domain.box([0, 0, 0], [10e-3, 10e-3, 10e-3], periodic=(True, False, False))
    st, cm, _, kw = _ok(domain=dom)
    sim = Simulation(st, cm, dom, gravity=(0, 0, 0))
    st.x[0, 0] = 12e-3    # 2 mm past the upper end: the same point as x = 2 mm
    sim.step(1)
    assert st.x[0, 0] == pytest.approx(2e-3, abs=1e-15)
