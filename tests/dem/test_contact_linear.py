"""Binary normal impact with the linear spring–dashpot law.

Analytic reference: the damped linear oscillator m* δ'' + c δ' + k δ = 0 started at δ = 0 returns to
δ = 0 after t_c = π / √(k/m* − (c/2m*)²) with rebound speed e v_0 when
c = −2 ln e √(m* k) / √(π² + ln² e) (e.g. Pöschel & Schwager, Computational Granular Dynamics,
Springer 2005, §3.1; Cundall & Strack 1979).
"""

import math

import numpy as np
import pytest

# submodule imports: tests/dem/ shadows the `dem` package name under pytest's default import mode
from dem.contact import ContactModel
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain

R = 1.0e-3
RHO = 2500.0
KN = 1.0e4
V0 = 0.5  # each sphere, towards the other [m/s]


def _impact(e: float, dt_safety: float, gap: float = 0.37e-6):
    """Two equal spheres on the x axis, approaching at ±V0; returns (e_measured, t_contact, t_c)."""
    x = np.array([[10e-3 - R - 0.5 * gap, 5e-3, 5e-3], [10e-3 + R + 0.5 * gap, 5e-3, 5e-3]])
    v = np.array([[V0, 0.0, 0.0], [-V0, 0.0, 0.0]])
    st = ParticleState.from_arrays(x, R, RHO, v=v)
    cm = ContactModel(restitution=e, friction=0.4, stiffness_normal=KN)
    dom = Domain.box([0, 0, 0], [20e-3, 10e-3, 10e-3])
    sim = Simulation(st, cm, dom, gravity=(0, 0, 0), dt_safety=dt_safety)
    m_eff = 0.5 * st.mass[0]
    t_c = cm.contact_time(m_eff, 0.5 * R)
    overlap = [2 * R - (st.x[1, 0] - st.x[0, 0])]
    times = [0.0]
    n_max = int(3 * t_c / sim.dt) + int(gap / (2 * V0) / sim.dt) + 10
    for _ in range(n_max):
        sim.step(1)
        overlap.append(2 * R - (st.x[1, 0] - st.x[0, 0]))
        times.append(sim.time)
    overlap = np.array(overlap)
    times = np.array(times)
    inside = np.flatnonzero(overlap > 0)
    assert inside.size > 0 and inside[-1] < len(overlap) - 1, "contact did not end"
    i0, i1 = inside[0], inside[-1]
    # linear interpolation of the δ = 0 crossings
    t_in = times[i0 - 1] + (times[i0] - times[i0 - 1]) * (-overlap[i0 - 1]) / (overlap[i0] - overlap[i0 - 1])
    t_out = times[i1] + (times[i1 + 1] - times[i1]) * overlap[i1] / (overlap[i1] - overlap[i1 + 1])
    v_rel_after = st.v[1, 0] - st.v[0, 0]
    return v_rel_after / (2 * V0), t_out - t_in, t_c


@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
def test_restitution_and_contact_time(e):
    # converged time step: the dashpot force jumps at δ = 0, a first-order error in Δt/t_c
    e_num, t_contact, t_c = _impact(e, dt_safety=1000.0)
    assert e_num == pytest.approx(e, rel=0.01)
    assert t_contact == pytest.approx(t_c, rel=0.02)


@pytest.mark.parametrize("e", [0.5, 0.9])
def test_restitution_default_time_step(e):
    # at the default Δt = t_c/20 the velocity-Verlet scheme with predicted dashpot velocities
    # still gives e within 1.5 % (see docs/dem.md, Integrator)
    e_num, t_contact, t_c = _impact(e, dt_safety=20.0)
    assert e_num == pytest.approx(e, rel=0.015)
    assert t_contact == pytest.approx(t_c, rel=0.02)


def test_contact_time_formula():
    # t_c = π / √(k/m* − (c/2m*)²) with c from e: for e → 1 it tends to π √(m*/k)
    cm = ContactModel(restitution=1.0, friction=0.0, stiffness_normal=KN)
    m = 1.0e-5
    assert cm.contact_time(m, R) == pytest.approx(math.pi * math.sqrt(m / KN), rel=1e-14)
    cm = ContactModel(restitution=0.5, friction=0.0, stiffness_normal=KN)
    c = cm.damping(m)
    ln = math.log(0.5)
    assert c == pytest.approx(-2 * ln * math.sqrt(m * KN) / math.sqrt(math.pi**2 + ln**2), rel=1e-14)
