"""Darcy–Brinkman flow through a uniform fixed bed: plug flow and the analytic pressure drop.

Uniform ε, β, ⟨v⟩_p = 0, inflow u = (U, 0) at x = 0, free-slip walls, p = 0 at x = L. The exact
solution is u ≡ U (no shear, so the Brinkman term vanishes) and, in both models,
ε ∇p = −β u (A) or ∇p = −(β/ε) u (B), i.e. Δp = p(0) − p(L) = β U L / ε with U the intrinsic
(interstitial) velocity: linear in x, hence exact in P1. β from (3.1).
"""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from mpi4py import MPI  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import FreeSlip, Pressure, Velocity  # noqa: E402
from vansfem.vans.closures import drag_lacaze  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402

RHO, ETA, D = 1000.0, 1e-3, 1e-3
L, H, U = 0.2, 0.05, 1e-3


def solve_bed(model, xi, phi, convection="none", dim=2, beta_scale=1.0):
    n = [8, 3] if dim == 2 else [6, 2, 2]
    upper = [L, H] if dim == 2 else [L, H, H]
    tm = box_mesh(MPI.COMM_WORLD, n, upper=upper)
    walls = ["bottom", "top"] + (["back", "front"] if dim == 3 else [])
    u_in = (U, 0.0) if dim == 2 else (U, 0.0, 0.0)
    s = VANSSolver(tm, [Velocity("left", u_in), Pressure("right", 0.0)] + [FreeSlip(w) for w in walls],
                   rho=RHO, eta=ETA, model=model, convection=convection)
    beta = beta_scale * float(drag_lacaze(phi, ETA, D, xi))
    s.set_particle_fields(eps=1.0 - phi, beta=beta, vp=0.0)
    s.solve_steady()
    pts = np.zeros((2, 3))
    pts[0, 1] = pts[1, 1] = H / 2
    pts[1, 0] = L
    if dim == 3:
        pts[:, 2] = H / 2
    dp = float(np.diff(s.pressure_at(pts))[0]) * -1.0
    ux = s.u.x.array.reshape(-1, dim)
    err_u = s.comm.allreduce(float(np.max(np.abs(ux - np.array(u_in)))), op=MPI.MAX)
    return dp, beta, err_u, s


@pytest.mark.parametrize("model", ["A", "B"])
@pytest.mark.parametrize("xi", [1.0, 2.0, 3.0])
def test_pressure_drop_equals_beta_U_L_over_eps(model, xi):
    phi = 0.55
    dp, beta, err_u, _ = solve_bed(model, xi, phi)
    exact = beta * U * L / (1.0 - phi)
    assert dp == pytest.approx(exact, rel=1e-6)
    assert abs(dp / exact - 1) < 1e-10  # in fact exact to round-off
    assert err_u < 1e-9 * U


def test_newton_and_3d_and_live_beta():
    # Convection does not change the plug flow; the same compiled solver responds to a new β.
    dp, beta, err_u, s = solve_bed("A", 2.0, 0.4, convection="newton")
    assert dp == pytest.approx(beta * U * L / 0.6, rel=1e-10) and err_u < 1e-14
    s.set_particle_fields(beta=2 * beta)
    s.solve_steady()
    dp2 = -float(np.diff(s.pressure_at(np.array([[0, H / 2, 0], [L, H / 2, 0]])))[0])
    assert dp2 == pytest.approx(2 * beta * U * L / 0.6, rel=1e-10)
    dp3, beta3, err3, _ = solve_bed("B", 1.0, 0.3, dim=3)
    assert dp3 == pytest.approx(beta3 * U * L / 0.7, rel=1e-10) and err3 < 1e-14
