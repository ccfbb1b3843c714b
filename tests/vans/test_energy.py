"""Discrete kinetic-energy balance of the semi-implicit convection (docs/theory.md §5.1).

Closed box (no slip), no gravity, no drag, no body force; a vortex released in a fluid whose ε varies
in time; steps at CFL ≥ 10 (CFL = Δt max_K |u|_K / h_K, h_K the cell diameter). With the skew-symmetric
"extrapolated" form the BDF1 scheme satisfies, for any ε(x, t) and any Δt (docs/theory.md §5.1),

    E^{n+1} − E^n + N^{n+1} + Δt D^{n+1} + Δt W^{n+1} = 0,
    E^n = ½∫ρ_f εⁿ|uⁿ|², N^{n+1} = ½∫ρ_f εⁿ|u^{n+1} − uⁿ|², D = ∫ε η_eff ½|∇u + ∇uᵀ|² (at n+1),
    W^{n+1} = ∫ p^{n+1} D_t ε   (the work of the pressure on the changing fluid volume, model A),

so E^{n+1} ≤ E^n − Δt W^{n+1}, and E is non-increasing whenever W = 0. BDF2 with ε constant in time
satisfies the same balance in the G-norm G^{n+1} = ¼∫ρ_f ε(|u^{n+1}|² + |2u^{n+1} − uⁿ|²), with
N^{n+1} = ¼∫ρ_f ε|u^{n+1} − 2uⁿ + uⁿ⁻¹|² (Dahlquist's G-stability identity for BDF2).
The identities hold to round-off (the same quadrature in the energies as in the solver).
"""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from dolfinx.fem import petsc as fpetsc  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.vans import forms  # noqa: E402
from vansfem.vans.boundary import NoSlip  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402
from vansfem.vans.timestep import cfl_number  # noqa: E402

N_CELLS = 12
CFL_MIN = 10.0
RHO, ETA = 1.0, 1e-4          # Re = U L ρ/η = 10⁴: convection-dominated


def vortex(x):
    """u = curl of sin²(πx) sin²(πy): no slip on the unit square, max |u| = 1."""
    return np.vstack([np.sin(np.pi * x[0]) ** 2 * np.sin(2 * np.pi * x[1]),
                      -np.sin(2 * np.pi * x[0]) * np.sin(np.pi * x[1]) ** 2])


def make_solver(convection, time_scheme, element=("Lagrange", 1), n=N_CELLS):
    tm = box_mesh(MPI.COMM_WORLD, [n, n])
    return VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top")], rho=RHO, eta=ETA,
                      convection=convection, time_scheme=time_scheme, particle_element=element)


class Energies:
    """The terms of the discrete energy balance, evaluated after a step (solver histories shifted)."""

    def __init__(self, s):
        c, dx = s.coefficients, s.dx
        u1, u0, e1, e0 = s.u_n, s.u_nm1, s.eps_n, s.eps_nm1      # u^{n+1}, uⁿ, ε^{n+1}, εⁿ
        self.s = s
        self.u_old = fem.Function(s.V)                            # uⁿ⁻¹ (BDF2), kept by the test
        self._dt = fem.Constant(s.mesh, PETSc.ScalarType(1.0))
        sym = ufl.grad(u1) + ufl.grad(u1).T
        eta_eff = c.eta * s.viscosity(1.0 - e1)
        self.forms = {
            "E1": fem.form(0.5 * RHO * e1 * ufl.inner(u1, u1) * dx),
            "E0": fem.form(0.5 * RHO * e0 * ufl.inner(u0, u0) * dx),
            "N": fem.form(0.5 * RHO * e0 * ufl.inner(u1 - u0, u1 - u0) * dx),
            "D": fem.form(0.5 * e1 * eta_eff * ufl.inner(sym, sym) * dx),
            "W": fem.form(s.p * (e1 - e0) / self._dt * dx),
            "G1": fem.form(0.25 * RHO * e1 * (ufl.inner(u1, u1) + ufl.inner(2 * u1 - u0, 2 * u1 - u0)) * dx),
            "G0": fem.form(0.25 * RHO * e1 * (ufl.inner(u0, u0)
                                              + ufl.inner(2 * u0 - self.u_old, 2 * u0 - self.u_old)) * dx),
            "N2": fem.form(0.25 * RHO * e1 * ufl.inner(u1 - 2 * u0 + self.u_old, u1 - 2 * u0 + self.u_old)
                           * dx),
        }

    def __call__(self, dt):
        self._dt.value = dt
        comm = self.s.comm
        return {k: comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM) for k, f in self.forms.items()}


def eps_smooth(t):
    """ε = 0.7 + 0.2 sin(2πt/7.3) cos(2πx) cos(2πy) ∈ [0.5, 0.9]; ∫ε constant (closed box: ∫D_tε = 0)."""
    a = 0.2 * np.sin(2 * np.pi * t / 7.3)
    return lambda x: 0.7 + a * np.cos(2 * np.pi * x[0]) * np.cos(2 * np.pi * x[1])


def _dt_for_cfl(s):
    s.u.interpolate(vortex)
    dt = CFL_MIN / cfl_number(s.u, 1.0)
    s.u.x.array[:] = 0.0
    return dt


def bdf1_balance(convection, n=N_CELLS, steps=8):
    """BDF1 with ε(x, t) smooth at CFL ≥ 10: per step the CFL, the terms of the balance relative to Eⁿ.

    Returns:
        Lists over the steps: "cfl" (of uⁿ over Δt), "work" (|W^{n+1}|/Eⁿ), "defect" ((E^{n+1} − Eⁿ +
        N^{n+1} + Δt (D^{n+1} + W^{n+1}))/Eⁿ) and "excess" ((E^{n+1} − Eⁿ + Δt W^{n+1})/Eⁿ, ≤ 0 for the
        inequality); on every rank (tests/vans/mpi_cases.py runs it on 2).
    """
    s = make_solver(convection, "bdf1", n=n)
    dt = _dt_for_cfl(s)
    s.initialise(u=vortex, eps=eps_smooth(0.0))
    en = Energies(s)
    out = {"cfl": [], "work": [], "defect": [], "excess": []}
    for k in range(steps):
        out["cfl"].append(cfl_number(s.u_n, dt))
        s.set_particle_fields(eps=eps_smooth((k + 1) * dt), beta=0.0, vp=0.0)
        s.step(dt)
        e = en(dt)
        out["work"].append(abs(e["W"]) / e["E0"])
        out["defect"].append((e["E1"] - e["E0"] + e["N"] + dt * (e["D"] + e["W"])) / e["E0"])
        out["excess"].append((e["E1"] - e["E0"] + dt * e["W"]) / e["E0"])
    s.destroy()
    return out


def check_bdf1_balance(r, convection):
    """The assertions on `bdf1_balance` (1 rank here, 2 ranks in tests/vans/test_mpi.py)."""
    assert min(r["work"]) > 1e-4, r              # ε does change: the pressure works on the fluid
    assert max(r["cfl"][1:]) >= CFL_MIN * 0.5, r  # the flow keeps CFL of order 10 over the run
    if convection == "extrapolated":
        # the identity to round-off, hence the inequality E^{n+1} ≤ Eⁿ − Δt W^{n+1}
        assert max(abs(d) for d in r["defect"]) < 1e-10, r
        assert max(r["excess"]) <= 0.0, r
    else:
        # the conservative form leaves ½∫ρ(D_tε + ∇·(εu*))|u|², which does not vanish: the test sees it
        assert max(abs(d) for d in r["defect"]) > 1e-4, r


@pytest.mark.parametrize("convection", ["extrapolated", "extrapolated-conservative"])
def test_energy_balance_bdf1_eps_varying_in_time(convection):
    check_bdf1_balance(bdf1_balance(convection), convection)


def _work_free_increment(s, proj, amplitude):
    """A DG0 change of ε invisible to the P1 continuity: ∫ q δε = 0 ∀ q ∈ P1, so W = ∫ p D_tε = 0.

    Chosen to harm the conservative scheme: δε ∝ −(|uⁿ|² − mean), projected onto the P1-orthogonal
    DG0 fields (δ ← r − Mᵀ(MMᵀ)⁻¹M r with M_ij = ∫ q_i χ_j).
    """
    M, MMt, ksp, r, y, my = proj
    w = fem.Function(s.E)
    w.interpolate(fem.Expression(-ufl.inner(s.u_n, s.u_n), s.E.element.interpolation_points))
    n_own = s.E.dofmap.index_map.size_local
    r.array[:] = w.x.array[:n_own]
    M.mult(r, my)
    ksp.solve(my, y)
    delta = r.duplicate()
    M.multTranspose(y, delta)
    delta.aypx(-1.0, r)                                            # δ = r − Mᵀ y
    scale = delta.norm(PETSc.NormType.INFINITY)
    out = fem.Function(s.E)
    out.x.array[:n_own] = amplitude * delta.array / scale
    out.x.scatter_forward()
    return out


def _p1_projector(s):
    q, e = ufl.TestFunction(s.Q), ufl.TrialFunction(s.E)
    M = fpetsc.assemble_matrix(fem.form(q * e * s.dx))
    M.assemble()
    MMt = M.matTransposeMult(M)
    ksp = PETSc.KSP().create(s.comm)
    ksp.setOperators(MMt)
    ksp.setType("cg")
    ksp.getPC().setType("jacobi")
    ksp.setTolerances(rtol=1e-14, atol=1e-30, max_it=2000)
    r = M.createVecRight()
    y, my = M.createVecLeft(), M.createVecLeft()
    return M, MMt, ksp, r, y, my


def dg0_work_free(convection, n=N_CELLS, steps=6):
    """BDF1 with a DG0 ε changing by work-free increments at CFL ≥ 10 (W = 0, `_work_free_increment`).

    Returns:
        Lists over the steps: "work" (Δt |W^{n+1}|/Eⁿ), "growth" ((E^{n+1} − Eⁿ)/Eⁿ) and "defect"
        ((E^{n+1} − Eⁿ + N^{n+1} + Δt D^{n+1})/Eⁿ), and "cfl" (of uⁿ over Δt); on every rank.
    """
    s = make_solver(convection, "bdf1", element=("DG", 0), n=n)
    dt = _dt_for_cfl(s)
    s.initialise(u=vortex, eps=0.7)
    proj = _p1_projector(s)
    en = Energies(s)
    out = {"cfl": [], "work": [], "growth": [], "defect": []}
    for _ in range(steps):
        out["cfl"].append(cfl_number(s.u_n, dt))
        delta = _work_free_increment(s, proj, 0.04)
        s.set_particle_fields(eps=s.eps_n.x.array + delta.x.array, beta=0.0, vp=0.0)
        s.step(dt)
        e = en(dt)
        out["work"].append(dt * abs(e["W"]) / e["E0"])
        out["growth"].append((e["E1"] - e["E0"]) / e["E0"])
        out["defect"].append((e["E1"] - e["E0"] + e["N"] + dt * e["D"]) / e["E0"])
    for obj in proj:
        obj.destroy()
    s.destroy()
    return out


def check_dg0_work_free(r, convection):
    """The assertions on `dg0_work_free` (1 rank here, 2 ranks in tests/vans/test_mpi.py)."""
    assert max(r["work"]) < 1e-10, r                 # work-free by construction
    assert max(r["cfl"][1:]) >= CFL_MIN * 0.5, r
    if convection == "extrapolated":
        assert max(r["growth"]) <= 1e-12, r          # the kinetic energy does not grow
        assert max(abs(d) for d in r["defect"]) < 1e-10, r
    else:
        assert max(r["growth"]) > 0, r               # the conservative form creates energy here


@pytest.mark.parametrize("convection", ["extrapolated", "extrapolated-conservative"])
def test_energy_nonincreasing_bdf1_dg0_eps_varying(convection):
    # The coupling's case: a DG0 ε. Its P1-orthogonal part changes in time, so the grains do no work
    # (W = 0) and the kinetic energy itself may not grow.
    check_dg0_work_free(dg0_work_free(convection), convection)


def test_energy_g_norm_bdf2():
    # BDF2, ε varying in space, constant in time: the G-norm energy decreases by N + Δt D exactly.
    s = make_solver("extrapolated", "bdf2")
    dt = _dt_for_cfl(s)
    eps = eps_smooth(7.3 / 4)                       # the extreme profile, ε ∈ [0.5, 0.9]
    s.initialise(u=vortex, eps=eps)
    en = Energies(s)
    s.set_particle_fields(beta=0.0, vp=0.0)
    s.step(dt)                                      # BDF1 start: E¹ ≤ E⁰
    e = en(dt)
    assert e["E1"] <= e["E0"]
    G = []
    for _ in range(8):
        en.u_old.x.array[:] = s.u_nm1.x.array
        s.step(dt)
        e = en(dt)
        assert abs(e["W"]) < 1e-12 * e["G0"] / dt
        assert abs(e["G1"] - e["G0"] + e["N2"] + dt * e["D"]) < 1e-10 * e["G0"], e
        assert e["G1"] <= e["G0"]
        G.append(e["G1"])
    assert G[-1] < G[0]
    assert s._a0.value == pytest.approx(1.5)        # it was BDF2
    s.destroy()


def test_energy_convection_form_is_skew():
    # ∫ b(u*; u, u) = ½∮_Γp ε (u*·n)₊|u|²: zero in a closed box for any u*, u (not only divergence-free).
    s = make_solver("extrapolated", "bdf1")
    rng = np.random.default_rng(0)
    for f_ in (s.u, s.u_n, s.u_nm1):
        f_.x.array[:] = rng.standard_normal(f_.x.array.size)
    s.eps.interpolate(eps_smooth(7.3 / 4))
    c = s.coefficients
    c.inv_dt.value = 0.0
    form = fem.form(forms.inertia("extrapolated", c, s.u, s.u, s.dx))
    grad_norm = ufl.inner(ufl.grad(s.u), ufl.grad(s.u)) ** 0.5
    scale = fem.form(RHO * s.eps * grad_norm * ufl.inner(s.u, s.u) ** 0.5 * s.dx)   # |each half| ≤ this
    val = s.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)
    ref = s.comm.allreduce(fem.assemble_scalar(scale), op=MPI.SUM)
    assert abs(val) < 1e-13 * ref
    s.destroy()
