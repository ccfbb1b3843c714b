"""vansfem.ibm.fluid builds its forms from vansfem.vans.forms: the penalised Navier–Stokes of (1.1)–(1.3).

Reference: the equations of docs/ibm.md §2 written out directly on Taylor–Hood (the forms the IBM fluid
had before it used the VANS residual),

    a(u, p; v, q) = ∫ (ρ a0/Δt) u·v − ρ (u ⊗ u*):∇v + 2η D(u):D(v) − p ∇·v − q ∇·u + (ρ/τ) α_h u·v,
    L(v) = ∫ (ρ g + G)·v + (ρ/τ) m_h·v − (ρ/Δt)(a1 uⁿ + a2 uⁿ⁻¹)·v,

against the lhs/rhs of `forms.momentum_residual` (model A, ε = 1, β = ρα_h/τ, ⟨v⟩_p = 0,
f = (ρ/τ) m_h + G) + `forms.continuity_residual` + `forms.conservative_convection`. The two differ by
integrations by parts only (∫ ∇p·v − ∮_traction p v·n = −∫ p ∇·v, ∫ u·∇q − ∮ q u·n = −∫ q ∇·u, and
2 D(u):D(v) = (∇u + ∇uᵀ):∇v), which hold exactly for the discrete fields, the face terms of periodic
faces cancelling in PᵀAP: the assembled operators agree to round-off, ‖A − A_ref‖_F ≤ 1e-12 ‖A_ref‖_F
(entries summed from ≲ 100 quadrature terms at ε_mach = 2.2e-16). Checked on a periodic box, a closed
box and a box with an open (traction) top, BDF2 with convection, and for the fractional velocity step
((ρ a0/Δt) M + K + penalty + convection from separate terms of the same residual).
"""

import numpy as np
import pytest

pytestmark = [pytest.mark.fluid]

ROUNDOFF = 1e-12


@pytest.fixture(autouse=True)
def _drop_options():
    """The flows set PETSc options of sub-solvers these tests never run: remove them afterwards."""
    yield
    from petsc4py import PETSc

    opts = PETSc.Options()
    for key in list(opts.getAll()):
        if key.startswith("forms_"):
            opts.delValue(key)


def _flow(kind, scheme="monolithic", convection="implicit"):
    import dolfinx_solver  # noqa: F401
    from dolfinx import mesh
    from mpi4py import MPI

    from vansfem.ibm.fluid import IBMFlow
    from vansfem.ibm.indicator import InterfaceModel

    n = 6
    msh = mesh.create_unit_square(MPI.COMM_WORLD, n, n, diagonal=mesh.DiagonalType.crossed)
    msh.topology.create_connectivity(1, 2)
    args = dict(lower=[0, 0], upper=[1, 1], gravity=[0.3, -9.81], pressure_gradient=[1.7, 0.4],
                inertia=True, bdf=2, scheme=scheme, convection=convection, prefix=f"forms_{kind}_")
    if kind == "periodic":
        args["periodic"] = (True, True)
    elif kind == "closed":
        args["noslip"] = mesh.locate_entities_boundary(msh, 1, lambda x: np.full(x.shape[1], True))
    else:   # walls on three sides, the top open
        args["noslip"] = mesh.locate_entities_boundary(
            msh, 1, lambda x: np.isclose(x[0], 0) | np.isclose(x[0], 1) | np.isclose(x[1], 0))
    fl = IBMFlow(msh, 1.3, 0.07, InterfaceModel.ro(1.0 / n), dt=0.05, **args)
    fl.set_grains(np.array([[0.43, 0.52]]), [0.2], np.array([[0.3, -0.2]]), np.array([1.1]))
    # a non-trivial history uⁿ, uⁿ⁻¹ and BDF2 coefficients
    fl.u_n.interpolate(lambda x: np.vstack([np.sin(2 * np.pi * x[1]), 0.5 * np.cos(2 * np.pi * x[0])]))
    fl.u_nm1.interpolate(lambda x: np.vstack([0.8 * np.sin(2 * np.pi * x[1]), 0.1 + 0 * x[0]]))
    fl._a0.value, fl._a1.value, fl._a2.value = 1.5, -2.0, 0.5
    fl._e0.value, fl._e1.value = 2.0, -1.0
    return fl


def _reference(fl, u, p, v, q, steady=False, pressure=None):
    """The penalised Navier–Stokes forms of docs/ibm.md §2, written out (p = pressure: lagged)."""
    import ufl
    from dolfinx import fem

    D = ufl.sym
    lam = fl.rho / fl.tau
    body = fem.Constant(fl.msh, np.asarray(fl.rho * fl.g + fl.G, dtype=float))
    a = (2 * fl.eta * ufl.inner(D(ufl.grad(u)), D(ufl.grad(v))) + lam * fl.alpha * ufl.inner(u, v)) * ufl.dx
    L = (ufl.inner(body, v) + lam * ufl.inner(fl.momentum, v)) * ufl.dx
    if pressure is None:
        a += (-p * ufl.div(v) - q * ufl.div(u)) * ufl.dx
    else:
        L += pressure * ufl.div(v) * ufl.dx
    if not steady:
        rdt = fl.rho / fl.dt
        a += rdt * fl._a0 * ufl.inner(u, v) * ufl.dx
        L += -rdt * ufl.inner(fl._a1 * fl.u_n + fl._a2 * fl.u_nm1, v) * ufl.dx
        w = fl._e0 * fl.u_n + fl._e1 * fl.u_nm1
        a += -fl.rho * ufl.inner(ufl.outer(u, w), ufl.grad(v)) * ufl.dx
    return a, L


def _assemble(a, L, bcs, constraint):
    from dolfinx import fem
    from dolfinx.fem import petsc as fp
    from petsc4py import PETSc

    A = fp.assemble_matrix(fem.form(a), bcs=bcs)
    A.assemble()
    b = fp.assemble_vector(fem.form(L))
    fp.apply_lifting(b, [fem.form(a)], bcs=[bcs])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fp.set_bc(b, bcs)
    if constraint is not None:
        A = constraint.reduce_matrix(A)
        b = constraint.reduce_vector(b)
    return A, b


def _rel(X, Y):
    D = X.copy()
    D.axpy(-1.0, Y)
    return D.norm() / Y.norm()


@pytest.mark.parametrize("kind", ["periodic", "closed", "open"])
@pytest.mark.parametrize("solve", ["step", "steady"])
def test_monolithic_forms_are_the_penalised_navier_stokes(kind, solve):
    import ufl

    from vansfem.vans.periodic import PeriodicConstraint

    fl = _flow(kind)
    c = None if kind != "periodic" else PeriodicConstraint(fl.W, fl.lower, fl.upper, fl.periodic)
    a, L = fl._solver_args[solve]
    (u, p), (v, q) = ufl.TrialFunctions(fl.W), ufl.TestFunctions(fl.W)
    a_ref, L_ref = _reference(fl, u, p, v, q, steady=solve == "steady")
    A, b = _assemble(a, L, fl.bcs, c)
    A_ref, b_ref = _assemble(a_ref, L_ref, fl.bcs, c)
    assert _rel(A, A_ref) < ROUNDOFF
    assert _rel(b, b_ref) < ROUNDOFF
    # the check can fail: dropping the do-nothing face term of the open top is seen (not round-off)
    if kind == "open" and solve == "step":
        n = ufl.FacetNormal(fl.msh)
        ds = fl._pressure_boundaries[0][0]
        A_bad, _ = _assemble(a + p * ufl.inner(v, n) * ds, L, fl.bcs, c)
        assert _rel(A_bad, A_ref) > 1e-4


@pytest.mark.parametrize("kind", ["periodic", "open"])
@pytest.mark.parametrize("convection", ["implicit", "explicit"])
def test_fractional_velocity_step_is_the_lagged_momentum_equation(kind, convection):
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fp
    from petsc4py import PETSc

    from vansfem.vans import forms

    fl = _flow(kind, scheme="fractional", convection=convection)
    # p* is periodic on a periodic box (a P1 field expanded from the reduced dofs)
    fl._p_star.interpolate(lambda x: np.sin(2 * np.pi * x[0]) + np.cos(2 * np.pi * x[1]) ** 2)
    s = fl._frac["velocity"]
    u, v = ufl.TrialFunction(fl.V), ufl.TestFunction(fl.V)
    a_ref, L_ref = _reference(fl, u, None, v, None, pressure=fl._p_star)
    if convection == "explicit":
        # the reference moves the extrapolated convection to the right-hand side
        w = fl._e0 * fl.u_n + fl._e1 * fl.u_nm1
        a_ref += fl.rho * ufl.inner(ufl.outer(u, w), ufl.grad(v)) * ufl.dx
        L_ref += fl.rho * ufl.inner(ufl.outer(w, w), ufl.grad(v)) * ufl.dx
    # the solver's operator: (ρ a0/Δt) M + K (fixed) + the varying part, over all cells here
    varying = fl._penalty_form(fl._dx)
    if convection == "implicit":
        varying += forms.conservative_convection(fl.coefficients, u, v, fl._dx)
    s.set_form(fem.form(varying))
    s.assemble_matrix(scales=(fl.rho * float(fl._a0.value) / fl.dt, 1.0))
    A_ref, b_ref = _assemble(a_ref, L_ref, s.bcs, s.c)
    assert _rel(s.Ar, A_ref) < ROUNDOFF
    b = fp.assemble_vector(s.L)
    fp.apply_lifting(b, [fem.form(a_ref)], bcs=[s.bcs])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fp.set_bc(b, s.bcs)
    if s.c is not None:
        b = s.c.reduce_vector(b)
    assert _rel(b, b_ref) < ROUNDOFF
