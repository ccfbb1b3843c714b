"""Preconditioner reuse (``reuse_preconditioner=True``): the same solution as a fresh solve every step.

A direct solver becomes GMRES on the last LU factorisation, an iterative one keeps its fieldsplit/GAMG
set-up; each rebuilds only when the iterations grow. The step is converged to ‖r‖ ≤ 1e-10 ‖r₀‖ (r₀ the
residual of the previous state), so after ten steps the two runs agree to ~1e-9 of the step's change;
we require 1e-7 of the velocity scale, the tolerance test_iterative.py uses between two solvers.
"""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from mpi4py import MPI  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure  # noqa: E402
from vansfem.vans.closures import drag_lacaze  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402

N_STEPS = 10


def phi(x, t):
    """A settling column with a smooth edge, its front advancing 0.02 cells per step (1.7 m/s)."""
    front = 0.5 + 0.02 * t / (12 * 1e-3)
    return 0.58 * 0.25 * (1 - np.tanh((x[0] - front) / 0.05)) * (1 - np.tanh((x[1] - 0.5) / 0.05))


def run(solver, reuse, element=("DG", 0)):
    tm = box_mesh(MPI.COMM_WORLD, [12, 12])
    s = VANSSolver(tm, [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)],
                   rho=1000.0, eta=1e-3, gravity=(0.0, -9.81), solver=solver, particle_element=element,
                   reuse_preconditioner=reuse)
    s.initialise(eps=lambda x: 1 - phi(x, 0.0))
    its = []
    for k in range(N_STEPS):
        t = (k + 1) * 1e-3
        s.set_particle_fields(eps=lambda x, t=t: 1 - phi(x, t),
                              beta=lambda x, t=t: drag_lacaze(phi(x, t), 1e-3, 1e-3, 2.0),
                              vp=lambda x, t=t: np.vstack([0 * x[0], -0.01 * phi(x, t) / 0.58]))
        info = s.step(1e-3)
        its.append(info.linear_iterations[0])
        m = info.mass
        assert abs(m.residual) <= m.bound + 1e-12 * (abs(m.storage) + abs(m.outflow))
    u, p, setups = s.u.x.array.copy(), s.p.x.array.copy(), s.n_preconditioner_setups
    s.destroy()
    return u, p, setups, its


def _max(a):
    return MPI.COMM_WORLD.allreduce(float(np.max(np.abs(a))) if a.size else 0.0, op=MPI.MAX)


def test_reuse_lagged_lu_matches_fresh_lu():
    u0, p0, setups0, _ = run("mumps", False)
    u1, p1, setups1, its = run("mumps", True)
    assert setups0 == N_STEPS
    assert setups1 < N_STEPS // 2, (setups1, its)         # the factorisation was kept
    assert max(its) <= 4 * 6                               # GMRES stays within its cap
    scale = _max(u0)
    assert scale > 1e-3
    # ten steps at 1e-10 of each step's residual: ~1e-9 (measured 4.7e-10); 10x margin
    assert _max(u1 - u0) < 1e-8 * scale
    assert _max(p1 - p0) < 1e-8 * _max(p0)


def test_reuse_iterative_as_accurate_as_fresh():
    um, pm, _, _ = run("mumps", False)
    u0, p0, setups0, _ = run("iterative", False)
    u1, p1, setups1, its = run("iterative", True)
    assert setups0 == N_STEPS and setups1 < N_STEPS // 2, (setups1, its)
    # FGMRES stops at 1e-10 of each step's residual, so the iterative solution differs from the LU one by
    # what the conditioning of the open-top saddle point makes of that: measured after ten steps
    # 1.3–1.7e-6 with a fresh set-up and 0.5–4.1e-6 with the kept one (1 and 2 ranks). The kept set-up
    # must stay within the same 1e-5 (an order above both); a preconditioner that degraded the solve
    # would stop on its iteration cap instead (KSP error).
    scale = _max(um)
    err0, err1 = _max(u0 - um) / scale, _max(u1 - um) / scale
    assert err0 < 1e-5 and err1 < 1e-5, (err0, err1)


def _column_solver(reuse=True):
    tm = box_mesh(MPI.COMM_WORLD, [12, 12])
    s = VANSSolver(tm, [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)],
                   rho=1000.0, eta=1e-3, gravity=(0.0, -9.81), solver="mumps", particle_element=("DG", 0),
                   reuse_preconditioner=reuse)
    s.initialise(eps=lambda x: 1 - phi(x, 0.0))
    return s


def _advance(s, k0, k1):
    for k in range(k0, k1):
        t = (k + 1) * 1e-3
        s.set_particle_fields(eps=lambda x, t=t: 1 - phi(x, t),
                              beta=lambda x, t=t: drag_lacaze(phi(x, t), 1e-3, 1e-3, 2.0),
                              vp=lambda x, t=t: np.vstack([0 * x[0], -0.01 * phi(x, t) / 0.58]))
        s.step(1e-3)


def test_reuse_lagged_lu_resumes_bit_for_bit():
    # A checkpoint in the middle of a lag (the factors of an earlier step in use) stores the matrix they
    # were computed from; the resumed solver factorises it, so it goes on exactly as the uninterrupted run,
    # which the checkpoint does not disturb (equal to the last bit: the collapse runs' resume contract,
    # tests/runs/test_checkpoint.py).
    ref = _column_solver()
    _advance(ref, 0, N_STEPS)
    first = _column_solver()
    _advance(first, 0, 4)
    setups = first.n_preconditioner_setups
    state = first.state_dict()
    assert "lagged_matrix_values" in state and setups < 4       # mid-lag: the factors of an earlier step
    _advance(first, 4, N_STEPS)                                  # the checkpointing run goes on
    resumed = _column_solver()
    resumed.load_state_dict(state)
    _advance(resumed, 4, N_STEPS)
    for s in (first, resumed):
        assert np.array_equal(s.u.x.array, ref.u.x.array) and np.array_equal(s.p.x.array, ref.p.x.array)
        assert s.n_preconditioner_setups == ref.n_preconditioner_setups
    assert ref.n_preconditioner_setups < N_STEPS // 2
    # another solver's matrix is refused by name
    other = VANSSolver(box_mesh(MPI.COMM_WORLD, [8, 8]), [NoSlip("bottom"), Pressure("top", 0.0)],
                       rho=1000.0, eta=1e-3, solver="mumps", particle_element=("DG", 0),
                       reuse_preconditioner=True)
    bad = {**other.state_dict(), "lagged_matrix_values": state["lagged_matrix_values"], "pc_refresh": 0}
    other.load_state_dict(bad)
    with pytest.raises(ValueError, match="lagged matrix"):
        other.step(1e-3)
    for s in (ref, first, resumed, other):
        s.destroy()
