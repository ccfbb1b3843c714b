"""IBM/DEM coupling (vansfem.ibm.coupling): a sphere settling through a periodic cell.

Conservation law: with the mean pressure gradient carrying the weight of the whole cell, the total
momentum m_p v_p + ρ (∫_Ω u dV − ∫_{V_j} u dV) of (1.4) stays zero (up to the one-step lag of the
staggered coupling, bounded by m_p g Δt_f). Consistency: at steady state the grain's drag equals
the fixed-array drag of the same mesh and penalty at the same relative superficial velocity
(Stokes flow is Galilean invariant).
"""

import json
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid]


def _run(run_mpi, *args):
    proc = run_mpi(HERE / "settling_case.py", *map(str, args), n=1, in_process=True)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def test_settling_sphere_conserves_momentum_and_falls(run_mpi):
    r = _run(run_mpi, 4, 6, 3)
    hist = r["hist"]
    m_p = 2.56 * 0.064                                   # ρ_p φ L³ of settling_case.py
    dt = hist[0]["t"]
    for h in hist:
        assert h["vp"] < 0 and h["U"] > 0               # the grain falls, the fluid flows back up
        # the staggered coupling lags one step: the first step's weight impulse m_p g Δt_f has no
        # fluid reaction yet; beyond that offset the momentum is conserved (it does not grow)
        assert abs(h["P"]) < m_p * 1.0 * dt
    assert abs(hist[-1]["P"]) <= abs(hist[0]["P"])
    assert abs(hist[-1]["vp"]) > abs(hist[0]["vp"])      # still accelerating, no blow-up


@pytest.mark.slow
def test_settling_sphere_reaches_the_fixed_array_drag(run_mpi):
    r = _run(run_mpi, 5, 80, 3)
    assert abs(r["drag_over_fixed"] - 1) < 0.02, r["drag_over_fixed"]


def test_direct_settling_sphere_conserves_momentum_and_falls(run_mpi):
    # the same cell with the direct forcing (fractional step, k = 3; F_j, T_j explicit, no stiff split, the
    # first sub-cycle at the buoyancy; the rate term on the solenoidal u, docs/ibm.md §3): the total momentum
    # m_p v_p + ρ(∫_Ω ũ − ∫_{V_j} u) is conserved up to the one-step lag, whose error per step is
    # ∝ Δt_f ΔF_j and fades as the grain nears its terminal velocity (measured |P| ≤ 2.7e-4 over 6 steps
    # against m_p g Δt_f = 8.4e-4; its steps −6.4e-5 … −1.7e-5); a momentum leak would add a constant step
    r = _run(run_mpi, 4, 6, 3, "direct")
    hist = r["hist"]
    m_p = 2.56 * 0.064
    dt = hist[0]["t"]
    for h in hist:
        assert h["vp"] < 0 and h["U"] > 0
        assert abs(h["P"]) < m_p * 1.0 * dt
    dP = np.diff([h["P"] for h in hist])
    assert abs(dP[-1]) < 0.5 * abs(dP[0]), dP
    assert abs(hist[-1]["vp"]) > abs(hist[0]["vp"])
