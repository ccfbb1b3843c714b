"""Implicit linear drag (docs/design.md §3): stable and monotone even for relaxation times ≪ Δt.

Analytic reference: m dv/dt = F + m g + β (u − v) has the fixed point (terminal velocity)
v_T = u + (F + m g)/β, approached as v − v_T ∝ exp(−t/τ) with τ = m/β. Each half kick is an
implicit Euler step, v − v_T ← (v − v_T)/(1 + (Δt/2)/τ): the factor lies in (0, 1) for every τ > 0,
so the approach is monotone (no overshoot) and the fixed point is exactly v_T.
"""

import numpy as np
import pytest

# submodule imports: tests/dem/ shadows the `dem` package name under pytest's default import mode
from dem.contact import ContactModel
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain

R = 1.0e-3
G = np.array([0.0, -9.81, 0.0])


def _sim(v0=(0.3, 0.2, -0.1)):
    st = ParticleState.from_arrays(np.array([[0.05, 0.05, 0.05]]), R, 2500.0,
                                   v=np.array([v0]))
    cm = ContactModel(restitution=0.5, friction=0.5, stiffness_normal=1e4)
    dom = Domain.box([0, 0, 0], [0.1, 0.1, 0.1], periodic=(True, True, True))
    return st, Simulation(st, cm, dom, gravity=G)


def test_stiff_drag_reaches_terminal_velocity_monotonically():
    st, sim = _sim()
    m = st.mass[0]
    tau = 1e-3 * sim.dt                      # relaxation time 1000 x below the time step
    beta = m / tau
    u = np.array([0.05, 0.0, 0.02])
    force = np.array([1e-5, 2e-5, 0.0])
    sim.set_external(force=force[None, :], drag_coefficient=np.array([beta]),
                     drag_velocity=u[None, :])
    v_t = u + (force + m * G) / beta
    dev = [st.v[0] - v_t]
    for _ in range(20):
        sim.step(1)
        dev.append(st.v[0] - v_t)
    dev = np.array(dev)
    # no oscillation: every component keeps its sign and shrinks in magnitude at every step
    # (down to the round-off floor eps of the velocities)
    eps = 4 * np.finfo(float).eps * max(np.abs(v_t).max(), np.abs(dev[0]).max())
    for c in range(3):
        d = dev[:, c]
        above = np.abs(d) > eps
        assert np.all(np.sign(d[above]) == np.sign(d[0]))
        assert np.all(np.abs(d[1:]) <= np.abs(d[:-1]) + eps)
    # the value: the analytic terminal velocity, to round-off
    np.testing.assert_allclose(st.v[0], v_t, rtol=0, atol=1e-12 * np.abs(v_t).max() + 1e-15)
    # and the implicit factor per step (two half kicks): 1/(1 + Δt/(2τ))²
    ratio = dev[1, 0] / dev[0, 0]
    assert ratio == pytest.approx(1.0 / (1.0 + 0.5 * sim.dt / tau) ** 2, rel=1e-6)


def test_resolved_drag_follows_exponential():
    st, sim = _sim(v0=(0.0, 0.0, 0.0))
    m = st.mass[0]
    tau = 200 * sim.dt
    sim.set_external(drag_coefficient=m / tau, drag_velocity=(0.1, 0.0, 0.0))
    v_t = np.array([0.1, 0.0, 0.0]) + m * G / (m / tau)
    sim.step(400)
    t = sim.time
    exact = v_t * (1.0 - np.exp(-t / tau))
    # implicit Euler half steps: decay factor (1 + Δt/2τ)^-2 per step = exp(−Δt/τ + Δt²/4τ² + ...),
    # a first-order rate error Δt/(4τ); the velocity error is then (t/τ)(Δt/4τ) e^{−t/τ} |v_T|
    bound = (t / tau) * (sim.dt / (4 * tau)) * np.exp(-t / tau) * np.abs(v_t)
    err = np.abs(st.v[0] - exact)
    assert np.all(err <= 1.05 * bound + 1e-15)
    assert err[0] > 0.9 * bound[0]          # and the error is that one (first order)


def test_external_force_and_torque():
    # a constant force F and torque T on a free sphere: v = F t / m, ω = T t / I (exact for Verlet)
    st, sim = _sim(v0=(0.0, 0.0, 0.0))
    f = np.array([[2e-6, 0.0, 0.0]])
    t = np.array([[0.0, 0.0, 3e-12]])
    sim.gravity[:] = 0.0
    sim.set_external(force=f, torque=t)
    sim.step(100)
    np.testing.assert_allclose(st.v[0], f[0] * sim.time / st.mass[0], rtol=1e-12)
    np.testing.assert_allclose(st.omega[0], t[0] * sim.time / st.inertia[0], rtol=1e-12)
