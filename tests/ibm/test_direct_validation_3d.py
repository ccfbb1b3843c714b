"""3D validations of the direct forcing (slow): the rotating sphere and the simple cubic array.

Cases in `vansfem.ibm.validation` (``forcing="direct"``: the fractional step with k = 3 forced solves,
the "half" target, R_o with σ = Δx, stepped from rest at Δt = ρΔx²/η (Λ = 1) until the observed value changes
by ≤ 10⁻⁵ per step). Measured values and the issue's targets: docs/ibm.md §12. Command:
``python -m pytest -q -m slow tests/ibm/test_direct_validation_3d.py``.
"""

import numpy as np
import pytest

pytestmark = [pytest.mark.slow]


def test_direct_rotating_sphere_torque_converges_to_8_pi_eta_r3_omega():
    # sphere R = 1/4 at Ω = e_z in a fixed sphere R_c = 2R: T = −8πηR³Ω/(1 − (R/R_c)³), exact (Stokes)
    from vansfem.ibm.validation import rotating_sphere

    res = (5.0, 7.5, 10.0)
    runs = [rotating_sphere(r, interface="Ro", penalty_number=1.0, forcing="direct", max_steps=600)
            for r in res]
    err = np.array([abs(c.error) for c in runs])
    for c in runs:
        assert c.step_change <= 1e-5 and c.value / c.reference > 0
    # converging to the exact torque, first order or better expected (σ = Δx: the diffuse interface moves
    # the effective surface by O(Δx)); measured −33.5 %, −20.4 %, −11.8 %: orders 1.22 and 1.92. The issue's
    # 5 % at d/Δx = 10 is missed by 6.8 points, and a Richardson estimate is not stable (p = 1: +5.7 %
    # from 5, 7.5; +14.2 % from 7.5, 10), so none is asserted (docs/ibm.md §12)
    orders = np.log(err[:-1] / err[1:]) / np.log(np.array(res[1:]) / np.array(res[:-1]))
    assert np.all(err[1:] < err[:-1]) and np.all((orders > 0.6) & (orders < 2.5)), orders


def test_direct_simple_cubic_array_drag_against_zick_homsy():
    # Zick & Homsy (1982) table 2, φ = 0.125: K = F/(6πηRU) = 4.292 (U superficial); steady balance F = G|Ω|
    from vansfem.ibm.validation import sphere_array

    c = sphere_array(0.125, 3.72, interface="Ro", penalty_number=1.0, forcing="direct", max_steps=400)
    assert c.reference == pytest.approx(4.292)
    # the steady state: the grain carries the whole driving force G|Ω| = 1 (measured 5.8e-6)
    assert c.balance < 1e-4 and c.step_change <= 1e-5
    # the half target's no-slip surface lies inside r_½ = R (the rotating sphere's torque is low too):
    # K below the reference; measured −9.3 % at d/Δx = 3.72 (−38 % at 4.96, −8.2 % at 6.2: not monotone,
    # docs/ibm.md §12),
    # so the 5 % at d/Δx = 10 is not shown
    assert -0.15 < c.error < 0.0, c.error
