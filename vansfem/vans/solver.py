"""The mesoscale VANS solver: Taylor–Hood P2–P1, porosity-weighted, implicit drag, BDF1/BDF2.

Typical use (the coupling's loop)::

    solver = VANSSolver(tagged_mesh, [NoSlip("bottom"), FreeSlip("left"), Pressure("top")],
                        rho=1000.0, eta=1e-3, gravity=(0.0, -9.81))
    solver.initialise(eps=eps0)                       # ε at t0 (also the BDF history)
    for n in range(n_steps):
        solver.set_particle_fields(eps=eps1, beta=beta1, vp=vp1)   # fields at t^{n+1}
        info = solver.step(dt)
        forces = solver.force_density_terms()        # UFL: −∇p, ∇·τ, drag coefficient …

Forms are compiled once in the constructor; every field the coupling changes (ε and its history, β,
⟨v⟩_p, an explicit force density, Δt and the BDF/extrapolation coefficients) is a dolfinx Function or
Constant, so nothing is re-compiled between steps.
"""

from __future__ import annotations

import itertools
import math
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import dolfinx_solver  # noqa: F401  (must precede dolfinx / petsc4py)
import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from dolfinx.fem import petsc as fpetsc
from mpi4py import MPI
from petsc4py import PETSc

from vansfem.vans import forms, nullspace, petsc_options, preconditioners
from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure, Velocity
from vansfem.vans.closures import ViscosityLaw

__all__ = ["VANSSolver", "StepInfo", "MassBalance"]

_COUNTER = itertools.count()
_TIME_SCHEMES = ("bdf1", "bdf2")


@dataclass
class MassBalance:
    """Discrete fluid-volume balance of the last solve: storage + outflow = residual ≈ 0.

    Attributes:
        storage: ∫ D_t ε dx [m³ s⁻¹] (per unit depth in 2D).
        outflow: ∮ ε u·n ds [m³ s⁻¹].
        residual: storage + outflow.
        bound: ‖r_p‖₁, the 1-norm of the continuity rows of the true linear residual b − Aδ of the last
            solve [m³ s⁻¹]. Since q = 1 = Σ_i q_i lies in the pressure space, storage + outflow equals
            −Σ_i r_{p,i}, so |residual| ≤ bound up to the round-off of the two integrals.
    """

    storage: float
    outflow: float
    residual: float
    bound: float = float("nan")


@dataclass
class StepInfo:
    """What one call of :meth:`VANSSolver.step` (or ``solve_steady``) did.

    Attributes:
        t: time reached [s].
        dt: step [s] (0 for a steady solve).
        nonlinear_iterations: Newton/Picard iterations (1 for a linear step).
        linear_iterations: Krylov iterations per nonlinear iteration (1 per solve for LU).
        assemble_time: wall time in assembly [s].
        solve_time: wall time in the linear solves [s].
        mass: mass balance after the solve.
        increments: norm of each Newton/Picard increment.
        linear_residuals: final Krylov residual norm ‖b − A δ‖ of each linear solve (0 for LU), as the
            Krylov method estimates it.
        rhs_norms: ‖b‖₂ of each linear solve (b = the residual of the state before the solve).
    """

    t: float
    dt: float
    nonlinear_iterations: int
    linear_iterations: list[int]
    assemble_time: float
    solve_time: float
    mass: MassBalance
    increments: list[float] = field(default_factory=list)
    linear_residuals: list[float] = field(default_factory=list)
    rhs_norms: list[float] = field(default_factory=list)


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _positive(name: str, x: Any) -> float:
    if not (_is_number(x) and math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}")
    return float(x)


class VANSSolver:
    """Volume-averaged Navier–Stokes on Taylor–Hood P2–P1 with given particle fields.

    Args:
        domain: a :class:`meshes._tagged.TaggedMesh` (mesh + facet tags + names) or a dolfinx Mesh
            (then ``facet_tags`` is required).
        bcs: boundary conditions (:mod:`vansfem.vans.boundary`), each on a facet tag or tag name.
        rho: fluid density ρ_f [kg m⁻³] (> 0).
        eta: fluid dynamic viscosity η [Pa s] (> 0).
        gravity: gravity vector g [m s⁻²] (default zero).
        model: "A" (default, −ε∇p on the fluid) or "B" (−∇p on the fluid); see :mod:`vansfem.vans.forms`.
        convection: "extrapolated" (semi-implicit, energy-stable skew-symmetric form, one linear solve
            per step), "newton", "extrapolated-conservative" (the conservative semi-implicit form, not
            energy-stable; kept for comparison) or "none" (Stokes–VANS). See :func:`forms.inertia`.
        time_scheme: "bdf2" (BDF1 on the first step) or "bdf1".
        viscosity: callable φ ↦ η_eff/η (numpy/UFL); default :class:`ViscosityLaw` order 1 (3.9).
        particle_element: (family, degree) of the particle fields ε, β, ⟨v⟩_p, f: ("Lagrange", 1)
            or ("DG", 0) for a coupling; a higher degree for verification.
        velocity_degree: k of the P_k–P_{k−1} Taylor–Hood pair (≥ 2).
        solver: a name of :data:`vansfem.vans.petsc_options.SOLVER_NAMES` or a PETSc options dict.
        quadrature_degree: one quadrature degree for every integral of the solve. Default: each term
            gets the degree UFL estimates for it, capped at 2k + 1 for P1/DG0 fields (+ (degree − 1) for
            higher-degree fields); on affine cells with P1/DG0 fields that integrates every term exactly
            with as few points as exactness needs (docs/theory.md §4).
        pressure_mean: mean pressure imposed in a closed domain [Pa].
        nonlinear_rtol: Newton/Picard stop: ‖δ‖ ≤ rtol ‖(u, p)‖.
        nonlinear_max_it: maximum Newton/Picard iterations.
        reuse_preconditioner: keep the preconditioner (the LU factors, or the fieldsplit/GAMG set-up
            and the Schur matrices) from one solve to the next and rebuild it only when the Krylov
            iterations grow (docs/vans.md, "Cost per step"). A direct solver (``ksp_type preonly`` with
            ``pc_type lu``) then becomes GMRES preconditioned by the last factorisation, stopped at a
            relative residual ``reuse_rtol``; the matrix the factorisation was computed from is kept
            (and checkpointed by :meth:`state_dict`, so a resumed run goes on bit for bit).
        reuse_rtol: relative tolerance ‖r‖ ≤ rtol ‖r₀‖ of the GMRES on a lagged factorisation (r₀ the
            residual of the previous state: the tolerance is relative to the step's change).
        reuse_max_iterations: rebuild the preconditioner after a solve that took more iterations
            (default 6 for a lagged factorisation; for an iterative solver 1.5× the fewest iterations
            since the last rebuild, at least 3 more).
        facet_tags: facet MeshTags (when ``domain`` is a bare Mesh).
        facet_names: name → tag (when ``domain`` is a bare Mesh).
        periodic: one bool per mesh axis: the axes along which (u, p) are periodic between the faces
            of the mesh's bounding box (nodes must match there; vansfem.vans.periodic). The faces get no
            boundary condition; each solve is the Galerkin problem PᵀAP on the periodic subspace, with a
            direct solver.

    Raises:
        ValueError: for any invalid parameter, before forms are compiled or anything is assembled.
    """

    def __init__(
        self,
        domain: Any,
        bcs: Sequence[Any],
        *,
        rho: float,
        eta: float,
        gravity: Sequence[float] | None = None,
        model: str = "A",
        convection: str = "extrapolated",
        time_scheme: str = "bdf2",
        viscosity: Callable[[Any], Any] | None = None,
        particle_element: tuple[str, int] = ("Lagrange", 1),
        velocity_degree: int = 2,
        solver: str | dict[str, Any] = "mumps",
        quadrature_degree: int | None = None,
        pressure_mean: float = 0.0,
        nonlinear_rtol: float = 1e-10,
        nonlinear_max_it: int = 25,
        reuse_preconditioner: bool = False,
        reuse_rtol: float = 1e-10,
        reuse_max_iterations: int | None = None,
        facet_tags: Any = None,
        facet_names: dict[str, int] | None = None,
        periodic: Sequence[bool] | None = None,
    ) -> None:
        # ---------------- validation (nothing compiled or assembled before this block ends) -------
        if isinstance(domain, dmesh.Mesh):
            msh = domain
            if facet_tags is None:
                raise ValueError("facet_tags is required when domain is a dolfinx Mesh")
            names = dict(facet_names or {})
        else:
            msh, facet_tags = domain.mesh, domain.facet_tags
            names = dict(domain.facet_names)
        if model not in forms.MODELS:
            raise ValueError(f"model must be one of {forms.MODELS}, got {model!r}")
        if convection not in forms.CONVECTIONS:
            raise ValueError(f"convection must be one of {forms.CONVECTIONS}, got {convection!r}")
        if time_scheme not in _TIME_SCHEMES:
            raise ValueError(f"time_scheme must be one of {_TIME_SCHEMES}, got {time_scheme!r}")
        rho = _positive("rho", rho)
        eta = _positive("eta", eta)
        gdim = msh.geometry.dim
        gvec = np.zeros(gdim) if gravity is None else np.asarray(gravity, dtype=float)
        if gvec.shape != (gdim,) or not np.all(np.isfinite(gvec)):
            raise ValueError(f"gravity must be {gdim} finite numbers, got {gravity!r}")
        if not (isinstance(velocity_degree, int) and velocity_degree >= 2):
            raise ValueError(f"velocity_degree must be an integer >= 2, got {velocity_degree!r}")
        fam, pdeg = particle_element
        if fam not in ("Lagrange", "P", "CG", "DG", "Discontinuous Lagrange"):
            raise ValueError(f"particle_element family must be Lagrange or DG, got {fam!r}")
        if not (isinstance(pdeg, int) and pdeg >= 0) or (pdeg == 0 and fam not in ("DG",
                                                                                   "Discontinuous Lagrange")):
            raise ValueError(f"particle_element degree must be >= 1 (>= 0 for DG), got {pdeg!r}")
        if quadrature_degree is not None and not (isinstance(quadrature_degree, int)
                                                  and quadrature_degree >= 1):
            raise ValueError(f"quadrature_degree must be a positive integer, got {quadrature_degree!r}")
        if not (_is_number(pressure_mean) and math.isfinite(pressure_mean)):
            raise ValueError(f"pressure_mean must be a finite number, got {pressure_mean!r}")
        _positive("nonlinear_rtol", nonlinear_rtol)
        if not (isinstance(nonlinear_max_it, int) and nonlinear_max_it >= 1):
            raise ValueError(f"nonlinear_max_it must be a positive integer, got {nonlinear_max_it!r}")
        _positive("reuse_rtol", reuse_rtol)
        if reuse_max_iterations is not None and not (isinstance(reuse_max_iterations, int)
                                                     and reuse_max_iterations >= 1):
            raise ValueError(f"reuse_max_iterations must be None or a positive integer, got "
                             f"{reuse_max_iterations!r}")
        if isinstance(solver, str):
            opts = petsc_options.named(solver)
        elif isinstance(solver, dict):
            opts = dict(solver)
        else:
            raise ValueError(f"solver must be a name or an options dict, got {solver!r}")
        self.viscosity = viscosity if viscosity is not None else ViscosityLaw("series", order=1)
        if not callable(self.viscosity):
            raise ValueError(f"viscosity must be callable phi -> eta_eff/eta, got {viscosity!r}")
        gdim_ = msh.geometry.dim
        periodic_axes = tuple(bool(a) for a in (periodic or ()))
        if len(periodic_axes) > gdim_ or (periodic is not None and not all(
                isinstance(a, bool | np.bool_) for a in periodic)):
            raise ValueError(f"periodic = {periodic!r}: allowed one bool per mesh axis ({gdim_})")
        periodic_axes = (periodic_axes + (False,) * gdim_)[:gdim_]
        if any(periodic_axes) and not (opts.get("ksp_type") == "preonly"
                                       and opts.get("pc_type") in ("lu", "cholesky")):
            raise ValueError(f"solver = {solver!r} with periodic = {periodic!r}: the periodic reduction "
                             "PᵀAP is solved with a direct solver only (allowed: 'mumps', 'superlu_dist')")
        resolved = self._resolve_bcs(msh, facet_tags, names, bcs)

        # ---------------- state --------------------------------------------------------------
        self.mesh = msh
        self.comm = msh.comm
        self.facet_tags = facet_tags
        self.facet_names = names
        self.model = model
        self.convection = convection
        self.time_scheme = time_scheme
        self.rho_value, self.eta_value, self.gravity_value = rho, eta, gvec
        self.pressure_mean = float(pressure_mean)
        self.nonlinear_rtol = float(nonlinear_rtol)
        self.nonlinear_max_it = nonlinear_max_it
        self.reuse_preconditioner = bool(reuse_preconditioner)
        self.reuse_rtol = float(reuse_rtol)
        self.reuse_max_iterations = reuse_max_iterations
        self.n_preconditioner_setups = 0
        self.prefix = f"vans{next(_COUNTER)}_"
        self.periodic = periodic_axes
        self.petsc_options = opts
        self.t = 0.0
        self.n_steps = 0
        self._dt_prev: float | None = None
        self._history_ready = False
        self.last_info: StepInfo | None = None

        k = velocity_degree
        V = fem.functionspace(msh, ("Lagrange", k, (gdim,)))
        Q = fem.functionspace(msh, ("Lagrange", k - 1))
        E = fem.functionspace(msh, (fam, pdeg))
        EV = fem.functionspace(msh, (fam, pdeg, (gdim,)))
        self.V, self.Q, self.E, self.EV = V, Q, E, EV
        self.u = fem.Function(V, name="u")
        self.p = fem.Function(Q, name="p")
        self.u_n = fem.Function(V, name="u_n")
        self.u_nm1 = fem.Function(V, name="u_nm1")
        self.eps = fem.Function(E, name="eps")
        self.eps_n = fem.Function(E, name="eps_n")
        self.eps_nm1 = fem.Function(E, name="eps_nm1")
        self.beta = fem.Function(E, name="beta")
        self.vp = fem.Function(EV, name="vp")
        self.force = fem.Function(EV, name="f")
        # model A's extra pressure weight φ_κ (zero unless the coupling's implicit exchange sets it)
        self.pressure_weight = fem.Function(E, name="phi_kappa")
        for f_ in (self.eps, self.eps_n, self.eps_nm1):
            f_.x.array[:] = 1.0

        def const(v: Any) -> fem.Constant:
            return fem.Constant(msh, PETSc.ScalarType(v))

        self._inv_dt, self._a0, self._a1, self._a2 = const(0.0), const(1.0), const(-1.0), const(0.0)
        self._e0, self._e1 = const(1.0), const(0.0)
        self.coefficients = forms.VANSCoefficients(
            rho=const(rho), eta=const(eta), g=fem.Constant(msh, gvec.astype(PETSc.ScalarType)),
            eps=self.eps, eps_n=self.eps_n, eps_nm1=self.eps_nm1, beta=self.beta, vp=self.vp,
            f=self.force, u_n=self.u_n, u_nm1=self.u_nm1, inv_dt=self._inv_dt, a0=self._a0,
            a1=self._a1, a2=self._a2, e0=self._e0, e1=self._e1, viscosity=self.viscosity,
            eps_p=self.pressure_weight,
        )
        # 2k + 1 integrates ε u·v exactly for P1 ε (tets: 15 points, triangles: 7 points); each term of
        # the solve gets its own exact degree up to that cap (forms.with_quadrature_degrees).
        qd = quadrature_degree if quadrature_degree is not None else 2 * k + 1 + max(0, pdeg - 1)
        self.quadrature_degree = qd
        self.dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": qd})
        self.ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags,
                              metadata={"quadrature_degree": qd})
        md = {"quadrature_degree": qd} if quadrature_degree is not None else {}
        self._dx_solve = ufl.Measure("dx", domain=msh, metadata=md)
        self._ds_solve = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags, metadata=md)
        self._setup_bcs(resolved)
        self._setup_forms()
        self._setup_linear_algebra()

    # =====================================================================================
    # validation helpers
    # =====================================================================================
    @staticmethod
    def _resolve_bcs(msh: dmesh.Mesh, facet_tags: Any, names: dict[str, int],
                     bcs: Sequence[Any]) -> list[tuple[Any, int, int | None]]:
        """Check the boundary conditions; return (bc, integer tag, normal axis or None)."""
        if facet_tags is None or facet_tags.dim != msh.topology.dim - 1:
            raise ValueError("facet_tags must be MeshTags of dimension tdim - 1")
        local = np.unique(facet_tags.values).astype(int).tolist()
        present = set(itertools.chain.from_iterable(msh.comm.allgather(local)))
        out = []
        seen: set[int] = set()
        for bc in bcs:
            if not isinstance(bc, (NoSlip, FreeSlip, Velocity, Pressure)):
                raise ValueError(f"unknown boundary condition {bc!r}; use NoSlip, FreeSlip, Velocity, "
                                 "Pressure")
            tag = bc.tag
            if isinstance(tag, str):
                if tag not in names:
                    raise ValueError(f"boundary tag name {tag!r} is unknown; known names: "
                                     f"{sorted(names)}")
                tag = names[tag]
            if not isinstance(tag, (int, np.integer)) or int(tag) not in present:
                raise ValueError(f"boundary tag {bc.tag!r} is not among the facet tags of the mesh "
                                 f"{sorted(present)}")
            tag = int(tag)
            if tag in seen:
                raise ValueError(f"boundary tag {bc.tag!r} has more than one boundary condition")
            seen.add(tag)
            axis = None
            if isinstance(bc, FreeSlip):
                axis = VANSSolver._normal_axis(msh, facet_tags, tag, bc.tag)
            if isinstance(bc, Pressure):
                if not (_is_number(bc.value) or callable(bc.value)):
                    raise ValueError(f"Pressure value on {bc.tag!r} must be a number or a callable of "
                                     f"the UFL coordinate, got {bc.value!r}")
            if isinstance(bc, Velocity) and not (callable(bc.value) or isinstance(bc.value, fem.Function)):
                val = np.asarray(bc.value, dtype=float)
                if val.shape != (msh.geometry.dim,) or not np.all(np.isfinite(val)):
                    raise ValueError(f"Velocity value on {bc.tag!r} must have {msh.geometry.dim} finite "
                                     f"components, got {bc.value!r}")
            out.append((bc, tag, axis))
        return out

    @staticmethod
    def _normal_axis(msh: dmesh.Mesh, facet_tags: Any, tag: int, label: Any) -> int:
        """Axis normal to the (plane) facet group ``tag``; ValueError if not axis-aligned."""
        fdim = msh.topology.dim - 1
        facets = facet_tags.find(tag)
        gdim = msh.geometry.dim
        lo = np.full(gdim, np.inf)
        hi = np.full(gdim, -np.inf)
        if facets.size:
            nodes = dmesh.entities_to_geometry(msh, fdim, facets)
            x = msh.geometry.x[nodes.ravel(), :gdim]
            lo, hi = x.min(axis=0), x.max(axis=0)
        lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        msh.comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        msh.comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        spread = hi - lo
        scale = float(np.max(spread)) if np.max(spread) > 0 else 1.0
        flat = np.flatnonzero(spread <= 1e-10 * scale)
        if flat.size != 1:
            raise ValueError(f"FreeSlip on {label!r}: the facets do not lie in one plane normal to a "
                             f"coordinate axis (extent per axis {spread.tolist()}); free slip is only "
                             "implemented on axis-aligned planes")
        return int(flat[0])

    def _check_fraction(self, f: fem.Function) -> None:
        n = f.function_space.dofmap.index_map.size_local * f.function_space.dofmap.index_map_bs
        a = f.x.array[:n]
        lo = self.comm.allreduce(float(a.min()) if a.size else np.inf, op=MPI.MIN)
        hi = self.comm.allreduce(float(a.max()) if a.size else -np.inf, op=MPI.MAX)
        if not (lo > 0.0 and hi <= 1.0) or not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"eps (fluid fraction) must lie in (0, 1] everywhere; got min={lo:.6g}, "
                             f"max={hi:.6g}")

    def _check_nonnegative(self, name: str, f: fem.Function) -> None:
        n = f.function_space.dofmap.index_map.size_local * f.function_space.dofmap.index_map_bs
        a = f.x.array[:n]
        lo = self.comm.allreduce(float(a.min()) if a.size else np.inf, op=MPI.MIN)
        if not (lo >= 0.0) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite and >= 0 everywhere; got min={lo:.6g}")

    def _check_finite(self, name: str, f: fem.Function) -> None:
        ok = bool(np.all(np.isfinite(f.x.array)))
        if not self.comm.allreduce(ok, op=MPI.LAND):
            raise ValueError(f"{name} must be finite everywhere")

    # =====================================================================================
    # set-up
    # =====================================================================================
    def _setup_bcs(self, resolved: list[tuple[Any, int, int | None]]) -> None:
        msh, V = self.mesh, self.V
        fdim = msh.topology.dim - 1
        msh.topology.create_connectivity(fdim, msh.topology.dim)
        self.bcs: list[fem.DirichletBC] = []
        self._timed_bcs: list[tuple[fem.Function, Callable[..., Any]]] = []
        self._linked_bcs: list[tuple[fem.Function, fem.Function]] = []
        self._pressure_boundaries: list[tuple[Any, Any]] = []
        self._pressure_tags: list[int] = []
        x = ufl.SpatialCoordinate(msh)
        for bc, tag, axis in resolved:
            facets = self.facet_tags.find(tag)
            if isinstance(bc, NoSlip):
                dofs = fem.locate_dofs_topological(V, fdim, facets)
                self.bcs.append(fem.dirichletbc(np.zeros(msh.geometry.dim, dtype=PETSc.ScalarType),
                                                dofs, V))
            elif isinstance(bc, FreeSlip):
                dofs = fem.locate_dofs_topological(V.sub(axis), fdim, facets)
                self.bcs.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(axis)))
            elif isinstance(bc, Velocity):
                dofs = fem.locate_dofs_topological(V, fdim, facets)
                if isinstance(bc.value, fem.Function):
                    if bc.value.function_space == V:
                        self.bcs.append(fem.dirichletbc(bc.value, dofs))
                    else:  # the caller's Function is re-interpolated before every solve
                        g = fem.Function(V, name=f"u_bc_{tag}")
                        g.interpolate(bc.value)
                        self._linked_bcs.append((g, bc.value))
                        self.bcs.append(fem.dirichletbc(g, dofs))
                elif callable(bc.value):
                    g = fem.Function(V, name=f"u_bc_{tag}")
                    fn = bc.value
                    timed = _takes_time(fn)
                    g.interpolate((lambda xx, f=fn: f(xx, self.t)) if timed else fn)
                    if timed:
                        self._timed_bcs.append((g, fn))
                    self.bcs.append(fem.dirichletbc(g, dofs))
                else:
                    val = np.asarray(bc.value, dtype=PETSc.ScalarType)
                    self.bcs.append(fem.dirichletbc(val, dofs, V))
            elif isinstance(bc, Pressure):
                p0 = bc.value(x) if callable(bc.value) else fem.Constant(msh, PETSc.ScalarType(bc.value))
                self._pressure_boundaries.append((self._ds_solve(tag), p0))
                self._pressure_tags.append(tag)
        self.closed = not self._pressure_boundaries

    def _setup_forms(self) -> None:
        c, msh = self.coefficients, self.mesh
        W = ufl.MixedFunctionSpace(self.V, self.Q)
        v, q = ufl.TestFunctions(W)
        du, dp = ufl.TrialFunctions(W)
        F = forms.residual(self.model, self.convection, c, self.u, self.p, v, q, self._dx_solve,
                           self._pressure_boundaries)
        F = forms.with_quadrature_degrees(F, self.quadrature_degree)
        J = ufl.derivative(F, self.u, du) + ufl.derivative(F, self.p, dp)
        self._F_ufl = F
        self.F_form = fem.form(ufl.extract_blocks(F))
        self.J_form = fem.form(ufl.extract_blocks(J))
        self.storage_form = fem.form(forms.mass_storage(c, self.dx))
        self.outflow_form = fem.form(forms.boundary_outflow(c, self.u, ufl.Measure("ds", domain=msh)))
        one = fem.Constant(msh, PETSc.ScalarType(1.0))
        self._volume = msh.comm.allreduce(fem.assemble_scalar(fem.form(one * ufl.dx(domain=msh))),
                                          op=MPI.SUM)
        self._p_int_form = fem.form(self.p * ufl.dx(domain=msh))
        self._bcs0 = fem.bcs_by_block(fem.extract_function_spaces(self.F_form), self.bcs)
        self._bcs1 = fem.bcs_by_block(fem.extract_function_spaces(self.J_form, 1), self.bcs)
        self._mass_forms = [self.storage_form, self.outflow_form]
        self._force_w = fem.Function(self.V, name="w_force")
        self._force_form = None
        self._force_exprs: dict[str, Any] = {}

    def _schur_forms(self) -> tuple[Any, Any]:
        """Weighted pressure mass and Laplacian forms of the Cahouet–Chabard preconditioner."""
        c = self.coefficients
        p, q = ufl.TrialFunction(self.Q), ufl.TestFunction(self.Q)
        eta_eff = forms.effective_viscosity(c)
        w_v = c.eps / eta_eff
        eps_g = c.eps if self.model == "A" else 1.0
        beta_t = c.beta if self.model == "A" else c.beta / c.eps
        # c_r floor: 1e-12 of the viscous scale η/D² keeps the weight finite where c_r = 0.
        diam = self._volume ** (1.0 / self.mesh.geometry.dim)
        floor = fem.Constant(self.mesh, PETSc.ScalarType(1e-12 * self.eta_value / diam**2))
        c_r = c.rho * c.eps * c.a0 * c.inv_dt + beta_t + floor
        w_r = c.eps * eps_g / c_r
        dx = self._dx_solve
        mass = w_v * p * q * dx
        lap = w_r * ufl.inner(ufl.grad(p), ufl.grad(q)) * dx
        if self.closed:  # shift the constant mode (S is singular there; FGMRES removes it)
            lap += 1e-2 * w_r / diam**2 * p * q * dx
        qd = self.quadrature_degree
        return (fem.form(forms.with_quadrature_degrees(mass, qd)),
                fem.form(forms.with_quadrature_degrees(lap, qd)))

    def _setup_linear_algebra(self) -> None:
        self._direct = (self.petsc_options.get("ksp_type") == "preonly"
                        and self.petsc_options.get("pc_type") in ("lu", "cholesky"))
        if self.reuse_preconditioner and self._direct:
            # Bit-reproducible GMRES on the lagged factorisation (a resumed run equals the uninterrupted
            # one): PETSc's VecMDot and VecMAXPY through BLAS gemv, its default, sum in an order that
            # depends on the vectors' addresses (measured: two identical runs in one process differed by
            # 1e-14); its plain loops do not. A process-wide PETSc option, set unless the user set it, and
            # set before this solver creates its vectors: a vector takes it when it is created (the first
            # solver of a process otherwise kept gemv, tests/vans/test_reuse.py).
            opts = PETSc.Options()
            for key in ("vec_mdot_use_gemv", "vec_maxpy_use_gemv"):
                if not opts.hasName(key):
                    opts[key] = 0
        self.A = fpetsc.create_matrix(self.J_form, kind="mpi")
        spaces = [self.V, self.Q]
        self.b = fpetsc.create_vector(spaces, kind="mpi")
        self.x = fpetsc.create_vector(spaces, kind="mpi")
        self.dx_vec = fpetsc.create_vector(spaces, kind="mpi")
        self._blocks = self.b.getAttr("_blocks")
        nu = self.V.dofmap.index_map.size_local * self.V.dofmap.index_map_bs
        npl = self.Q.dofmap.index_map.size_local
        rstart = self.A.getOwnershipRange()[0]
        self.is_u = PETSc.IS().createStride(nu, rstart, 1, comm=self.comm)
        self.is_p = PETSc.IS().createStride(npl, rstart + nu, 1, comm=self.comm)
        self.is_u.setBlockSize(self.mesh.geometry.dim)
        self.nullspace = None
        self._periodic = self._periodic_reduction() if any(self.periodic) else None
        if self._periodic is not None:
            # the Galerkin problem on the periodic subspace: Pᵀ A P δ_r = Pᵀ b, δ = P δ_r
            self.A_r: Any = None
            self.b_r = self._periodic.P.createVecRight()
            self.dx_r = self._periodic.P.createVecRight()
            self._nullspace_r = None
            if self.closed:  # the constant pressure of the reduced space
                ns = self._periodic.reduced_block_indicator(1)
                ns.normalize()
                self._nullspace_r = PETSc.NullSpace().create(vectors=[ns], comm=self.comm)
                self._ns_vec = ns
        elif self.closed:
            ns = self.A.createVecRight()
            ns.set(0.0)
            ns.array[nu:nu + npl] = 1.0
            ns.normalize()
            self.nullspace = PETSc.NullSpace().create(vectors=[ns], comm=self.comm)
            self.A.setNullSpace(self.nullspace)
            self.A.setTransposeNullSpace(self.nullspace)
            self._ns_vec = ns
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOperators(self.A)
        ksp.setOptionsPrefix(self.prefix)
        opts = PETSc.Options()
        opts.prefixPush(self.prefix)
        for key, val in self.petsc_options.items():
            opts[key] = "" if val is None else val
        opts.prefixPop()
        ksp.setFromOptions()
        self.ksp = ksp
        if self.reuse_preconditioner:
            if self._direct:  # GMRES on the lagged factorisation (right-preconditioned: true residual)
                max_it = self.reuse_max_iterations or 6
                ksp.setType("gmres")
                ksp.setGMRESRestart(4 * max_it)
                ksp.setPCSide(PETSc.PC.Side.RIGHT)
                ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
                ksp.setTolerances(rtol=self.reuse_rtol, atol=0.0, max_it=4 * max_it)
            ksp.setErrorIfNotConverged(False)
        self._pc_fresh_its: int | None = None
        self._pc_refresh = True
        # reuse with a direct solver: the matrix P the lagged factorisation was computed from (the KSP's
        # preconditioning matrix; the operator A is assembled every step). A checkpoint stores P's
        # values, so a resumed run factorises the same matrix and goes on bit for bit (state_dict).
        self._lagged: Any = None
        self._lagged_pending: np.ndarray | None = None
        self._r_vec = self.b.duplicate()
        self.schur = None
        self._algebraic_laplacian = False
        pc = ksp.getPC()
        if pc.getType() == PETSc.PC.Type.FIELDSPLIT:
            self.is_u.compose("nearnullspace", self._rigid_body_modes())
            pc.setFieldSplitIS(("u", self.is_u), ("p", self.is_p))
            if self.petsc_options.get("fieldsplit_p_pc_type") == "python":
                mform, lform = self._schur_forms()
                self._mass_form, self._lap_form = mform, lform
                M = fpetsc.create_matrix(mform)
                # open domains: the Laplacian part from the operator (`_assemble_algebraic_laplacian`)
                self._algebraic_laplacian = not self.closed
                L = None if self._algebraic_laplacian else fpetsc.create_matrix(lform)
                if self._algebraic_laplacian:
                    self._B = self._Bt = None
                    self._diag = self.A.createVecRight()
                    self._inv_diag_u = PETSc.Vec().createMPI((self.is_u.getLocalSize(), PETSc.DECIDE),
                                                             comm=self.comm)
                self._p_bcs = []
                if self._pressure_tags:
                    fdim = self.mesh.topology.dim - 1
                    facets = np.concatenate([self.facet_tags.find(t) for t in self._pressure_tags])
                    dofs = fem.locate_dofs_topological(self.Q, fdim, facets)
                    self._p_bcs = [fem.dirichletbc(PETSc.ScalarType(0.0), dofs, self.Q)]
                self.schur = preconditioners.SchurContext(mass=M, laplacian=L)
                preconditioners.register(self.prefix, self.schur)

    def _rigid_body_modes(self) -> Any:
        """Orthonormal rigid-body modes of the velocity space (near-null space for GAMG)."""
        return nullspace.near_nullspace(self.V)

    def _periodic_reduction(self) -> Any:
        """The prolongation of the blocked (u, p) system on the periodic axes of the mesh's bounding box."""
        from vansfem.vans.periodic import BlockPeriodicConstraint, PeriodicConstraint

        x = self.mesh.geometry.x[:, : self.mesh.geometry.dim]
        lower = x.min(axis=0, initial=np.inf)
        upper = x.max(axis=0, initial=-np.inf)
        self.comm.Allreduce(MPI.IN_PLACE, lower, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, upper, op=MPI.MAX)
        return BlockPeriodicConstraint([PeriodicConstraint(W, lower, upper, self.periodic)
                                        for W in (self.V, self.Q)])

    def _ksp_solve(self) -> None:
        """KSP solve of A δ = b, or of its periodic reduction (then δ = P δ_r)."""
        if self._periodic is None:
            self.ksp.solve(self.b, self.dx_vec)
            return
        self._periodic.reduce_vector(self.b, self.b_r)
        if self._nullspace_r is not None:
            self._nullspace_r.remove(self.b_r)
        self.ksp.solve(self.b_r, self.dx_r)
        if self._nullspace_r is not None:
            self._nullspace_r.remove(self.dx_r)
        self._periodic.expand(self.dx_r, self.dx_vec)

    # =====================================================================================
    # particle fields
    # =====================================================================================
    def _assign(self, target: fem.Function, value: Any, name: str) -> None:
        if value is None:
            return
        bs = target.function_space.dofmap.index_map_bs
        n_owned = target.function_space.dofmap.index_map.size_local * bs
        if isinstance(value, fem.Function):
            if value.function_space == target.function_space:
                target.x.array[:] = value.x.array
            else:
                target.interpolate(value)
        elif _is_number(value):
            target.x.array[:] = float(value)
        elif callable(value):
            target.interpolate(value)
        else:
            arr = np.asarray(value, dtype=float)
            if bs > 1 and arr.shape == (bs,):
                target.x.array.reshape(-1, bs)[:] = arr
            elif arr.ndim == 1 and arr.size == target.x.array.size:
                target.x.array[:] = arr
            elif arr.ndim == 1 and arr.size == n_owned:
                target.x.array[:n_owned] = arr
                target.x.scatter_forward()
            else:
                raise ValueError(f"{name}: cannot assign an array of shape {arr.shape} to a field with "
                                 f"{n_owned} owned values (block size {bs})")

    def set_particle_fields(self, eps: Any = None, beta: Any = None, vp: Any = None,
                            force: Any = None) -> None:
        """Set the particle fields at the new time level t^{n+1} (before :meth:`step`).

        Each argument may be None (unchanged), a number (or a gdim-vector for ⟨v⟩_p and f), a
        dolfinx Function (copied if in the solver's space, interpolated otherwise), a callable f(x)
        or an array of dof values (owned or owned + ghosts). Values are validated on all ranks.

        Args:
            eps: fluid fraction ε ∈ (0, 1] [-].
            beta: drag coefficient β ≥ 0 [kg m⁻³ s⁻¹] (the closure's β; model B divides it by ε).
            vp: mean particle velocity ⟨v⟩_p [m s⁻¹].
            force: explicit force density on the fluid [N m⁻³].

        Raises:
            ValueError: ε outside (0, 1], β < 0 or non-finite values.
        """
        self._assign(self.eps, eps, "eps")
        self._assign(self.beta, beta, "beta")
        self._assign(self.vp, vp, "vp")
        self._assign(self.force, force, "force")
        self.fields_updated(eps is not None, beta is not None, vp is not None, force is not None)

    def fields_updated(self, eps: bool = True, beta: bool = True, vp: bool = True,
                       force: bool = True) -> None:
        """Validate the particle fields after writing into ``solver.eps.x.array`` etc. directly."""
        if eps:
            self._check_fraction(self.eps)
        if beta:
            self._check_nonnegative("beta", self.beta)
        if vp:
            self._check_finite("vp", self.vp)
        if force:
            self._check_finite("force", self.force)

    def initialise(self, u: Any = None, eps: Any = None, p: Any = None, t: float = 0.0) -> None:
        """Set the initial state: u⁰ (also uⁿ⁻¹), ε⁰ (also the new level and εⁿ⁻¹), p⁰, t⁰.

        The next :meth:`step` is a BDF1 step. Omitted arguments keep their current values.
        """
        if not (_is_number(t) and math.isfinite(t)):
            raise ValueError(f"t must be a finite number, got {t!r}")
        if eps is not None:
            self._assign(self.eps, eps, "eps")
            self._check_fraction(self.eps)
        if u is not None:
            self._assign(self.u, u, "u")
            self._check_finite("u", self.u)
        if p is not None:
            self._assign(self.p, p, "p")
        for dst in (self.eps_n, self.eps_nm1):
            dst.x.array[:] = self.eps.x.array
        for dst in (self.u_n, self.u_nm1):
            dst.x.array[:] = self.u.x.array
        self.t = float(t)
        self.n_steps = 0
        self._dt_prev = None
        self._history_ready = True

    # =====================================================================================
    # solving
    # =====================================================================================
    @property
    def num_dofs(self) -> int:
        """Global number of unknowns (velocity + pressure)."""
        return (self.V.dofmap.index_map.size_global * self.V.dofmap.index_map_bs
                + self.Q.dofmap.index_map.size_global)

    def _set_time_coefficients(self, dt: float) -> None:
        first = self.n_steps == 0 or self._dt_prev is None
        if self.time_scheme == "bdf1" or first:
            a, e = (1.0, -1.0, 0.0), (1.0, 0.0)
        else:
            w = dt / self._dt_prev
            a = ((1 + 2 * w) / (1 + w), -(1 + w), w * w / (1 + w))
            e = (1 + w, -w)
        self._inv_dt.value = 1.0 / dt
        self._a0.value, self._a1.value, self._a2.value = a
        self._e0.value, self._e1.value = e

    def step(self, dt: float) -> StepInfo:
        """Advance from t to t + dt with the particle fields currently set (those of t + dt).

        Args:
            dt: time step Δt [s] (> 0).

        Returns:
            StepInfo of the step.

        Raises:
            ValueError: dt ≤ 0 or not finite.
            RuntimeError: the nonlinear iteration did not converge.
        """
        dt = _positive("dt", dt)
        if not self._history_ready:
            self.initialise(eps=None, u=None, t=self.t)
        self._set_time_coefficients(dt)
        t_new = self.t + dt
        for g, fn in self._timed_bcs:
            g.interpolate(lambda xx, f=fn: f(xx, t_new))
        info = self._solve(picard=False)
        info.dt, info.t = dt, t_new
        self.u_nm1.x.array[:] = self.u_n.x.array
        self.u_n.x.array[:] = self.u.x.array
        self.eps_nm1.x.array[:] = self.eps_n.x.array
        self.eps_n.x.array[:] = self.eps.x.array
        self.t = t_new
        self._dt_prev = dt
        self.n_steps += 1
        self.last_info = info
        return info

    def solve_steady(self) -> StepInfo:
        """Solve the steady problem (∂/∂t terms dropped) with the current fields.

        Newton for ``convection="newton"``, Picard (u* = previous iterate) for the extrapolated ones, one
        linear solve for "none". The state (u, p) is the initial guess; the time history is not touched
        except that uⁿ is used as the Picard advecting velocity.
        """
        self._inv_dt.value = 0.0
        self._a0.value, self._a1.value, self._a2.value = 1.0, -1.0, 0.0
        self._e0.value, self._e1.value = 1.0, 0.0
        saved = self.u_n.x.array.copy()
        try:
            info = self._solve(picard=self.convection.startswith("extrapolated"))
        finally:
            self.u_n.x.array[:] = saved
        info.dt, info.t = 0.0, self.t
        self.last_info = info
        return info

    def _assemble_residual(self) -> None:
        b, x = self.b, self.x
        b.setAttr("_blocks", self._blocks)
        x.setAttr("_blocks", self._blocks)
        with b.localForm() as bl:
            bl.set(0.0)
        fpetsc.assemble_vector(b, self.F_form)
        fpetsc.apply_lifting(b, self.J_form, bcs=self._bcs1, x0=x, alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, self._bcs0, x0=x, alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def _assemble_operators(self, schur: bool = True) -> None:
        self.A.zeroEntries()
        fpetsc.assemble_matrix(self.A, self.J_form, bcs=self.bcs)
        self.A.assemble()
        if self._periodic is not None:
            first = self.A_r is None
            self.A_r = self._periodic.reduce_matrix(self.A, self.A_r)
            if first:
                if self._nullspace_r is not None:
                    self.A_r.setNullSpace(self._nullspace_r)
                self.ksp.setOperators(self.A_r)
        if schur:
            self._assemble_schur()

    def _assemble_schur(self) -> None:
        if self.schur is None:
            return
        M = self.schur.mass
        M.zeroEntries()
        fpetsc.assemble_matrix(M, self._mass_form)
        M.assemble()
        if self._algebraic_laplacian:
            self._assemble_algebraic_laplacian()
            return
        L = self.schur.laplacian
        L.zeroEntries()
        fpetsc.assemble_matrix(L, self._lap_form, bcs=self._p_bcs)
        L.assemble()

    def _assemble_algebraic_laplacian(self) -> None:
        """L_w = A_pu diag(A_uu)⁻¹ A_up from the assembled operator (open domains).

        The reaction part of Cahouet–Chabard, B (c_r M_u)⁻¹ Bᵀ, taken from the operator itself: on a
        `Pressure` boundary the pressure dofs are unknowns coupled to the free normal velocity through
        the boundary term of Bᵀ, which a Laplacian assembled with p = 0 there (identity rows) misses by
        orders of magnitude (3D open top: 100–130 FGMRES iterations against 20–27 with this matrix,
        docs/vans.md). A_pu = A_upᵀ here, so L_w is symmetric positive definite where the top is open.
        """
        A = self.A
        self._B = A.createSubMatrix(self.is_p, self.is_u, submat=self._B)
        self._Bt = A.createSubMatrix(self.is_u, self.is_p, submat=self._Bt)
        A.getDiagonal(self._diag)
        d = self._diag.getSubVector(self.is_u)
        self._inv_diag_u.array[:] = 1.0 / d.array
        self._diag.restoreSubVector(self.is_u, d)
        self._Bt.diagonalScale(L=self._inv_diag_u)
        L = self._B.matMult(self._Bt, result=self.schur.laplacian)
        self.schur.laplacian = L

    def _normalise_pressure(self) -> bool:
        """Shift p to the mean ``pressure_mean`` in a closed domain; True if it did."""
        if not self.closed:
            return False
        mean = self.comm.allreduce(fem.assemble_scalar(self._p_int_form), op=MPI.SUM) / self._volume
        self.p.x.array[:] += self.pressure_mean - mean
        return True

    def _linear_solve(self) -> tuple[int, float]:
        """Solve A δ = b; with ``reuse_preconditioner`` keep the preconditioner while it works.

        Returns:
            (Krylov iterations, including a repeated solve after a rebuild; final residual estimate).
        """
        ksp = self.ksp
        if not self.reuse_preconditioner:
            self.n_preconditioner_setups += 1
            self._ksp_solve()
            return max(1, ksp.getIterationNumber()), float(ksp.getResidualNorm())
        refresh = self._pc_refresh
        restored = False
        if self._direct and self._lagged_pending is not None and not refresh:
            self._restore_lagged_matrix()        # a resumed run: factorise the checkpointed P
            restored = True
        if refresh:
            self._assemble_schur()
            self._refresh_lagged_matrix()
            self.n_preconditioner_setups += 1
        ksp.getPC().setReusePreconditioner(not (refresh or restored))
        self._ksp_solve()
        its = ksp.getIterationNumber()
        if ksp.getConvergedReason() < 0 and not refresh:
            self._assemble_schur()               # the lagged preconditioner failed: rebuild, solve again
            self._refresh_lagged_matrix()
            self.n_preconditioner_setups += 1
            ksp.getPC().setReusePreconditioner(False)
            self._ksp_solve()
            refresh, its = True, its + ksp.getIterationNumber()
        # With a fresh factorisation the first GMRES iterate is the LU solution itself: accepted even if
        # the relative tolerance lies below its round-off (a residual that is already round-off).
        if ksp.getConvergedReason() < 0 and not self._direct:
            raise RuntimeError(f"VANS linear solve failed (KSP reason {ksp.getConvergedReason()}) "
                               "with a fresh preconditioner")
        last = ksp.getIterationNumber()
        # the reference: the fewest iterations since the last rebuild (the first solve after it may be
        # a hard one, e.g. the BDF1 start)
        self._pc_fresh_its = last if refresh or self._pc_fresh_its is None else min(self._pc_fresh_its, last)
        if self._direct:
            limit = self.reuse_max_iterations or 6
        else:
            best = self._pc_fresh_its
            limit = self.reuse_max_iterations or max(int(1.5 * best), best + 3)
        self._pc_refresh = last > limit
        return max(1, its), float(ksp.getResidualNorm())

    def _ksp_operator(self) -> Any:
        """The operator the KSP solves with: A, or Pᵀ A P on the periodic subspace."""
        return self.A if self._periodic is None else self.A_r

    def _refresh_lagged_matrix(self) -> None:
        """P ← the current operator (direct solver with reuse): the next solve factorises it."""
        if not self._direct:
            return
        op = self._ksp_operator()
        if self._lagged is None:
            self._lagged = op.duplicate(copy=True)
            ns = op.getNullSpace()
            if ns is not None:
                self._lagged.setNullSpace(ns)
            self.ksp.setOperators(op, self._lagged)
        else:
            op.copy(self._lagged, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self._lagged_pending = None

    def _restore_lagged_matrix(self) -> None:
        """P ← the checkpointed values (same mesh, partition and sparsity as the run that stored them)."""
        values = self._lagged_pending
        self._refresh_lagged_matrix()            # the structure (and the KSP's preconditioning matrix)
        ai, aj, av = self._lagged.getValuesCSR()
        if values.shape != av.shape:
            raise ValueError(f"VANS solver: the checkpointed lagged matrix has {values.size} local values, "
                             f"this solver's has {av.size} (another mesh, partition or solver)")
        self._lagged.zeroEntries()
        self._lagged.setValuesCSR(ai, aj, values)
        self._lagged.assemble()

    def _continuity_residual_l1(self) -> float:
        """‖r_p‖₁ of the true residual r = b − A δ of the last solve, over the continuity rows.

        The continuity rows are linear in (u, p), so r_p is the discrete continuity residual of the new
        state; with q = 1 = Σ_i q_i it bounds the volume balance: |∫D_tε + ∮εu·n| ≤ ‖r_p‖₁.
        """
        if self._periodic is not None:  # the reduced rows: q = 1 is P 1_r, so Σ_p (Pᵀr) = Σ_p r
            r = self.b_r.duplicate()
            self.A_r.mult(self.dx_r, r)
            r.aypx(-1.0, self.b_r)
            is_p = self._periodic.reduced_is(1)
            rp = r.getSubVector(is_p)
            val = rp.norm(PETSc.NormType.NORM_1)
            r.restoreSubVector(is_p, rp)
            r.destroy()
            return float(val)
        r = self._r_vec
        self.A.mult(self.dx_vec, r)
        r.aypx(-1.0, self.b)
        rp = r.getSubVector(self.is_p)
        val = rp.norm(PETSc.NormType.NORM_1)
        r.restoreSubVector(self.is_p, rp)
        return float(val)

    def _solve(self, picard: bool) -> StepInfo:
        for g, src in self._linked_bcs:
            g.interpolate(src)
        linear = self.convection != "newton" and not picard
        t_asm = t_sol = 0.0
        its: list[int] = []
        incs: list[float] = []
        res: list[float] = []
        rhs: list[float] = []
        cont = 0.0
        converged = False
        fpetsc.assign([self.u, self.p], self.x)
        for _ in range(self.nonlinear_max_it):
            t0 = time.perf_counter()
            self._assemble_residual()
            self._assemble_operators(schur=not self.reuse_preconditioner)
            if self.nullspace is not None:
                self.nullspace.remove(self.b)
            rhs.append(self.b.norm())
            t1 = time.perf_counter()
            n_its, r_norm = self._linear_solve()
            t2 = time.perf_counter()
            t_asm += t1 - t0
            t_sol += t2 - t1
            its.append(n_its)
            res.append(r_norm)
            cont = self._continuity_residual_l1()
            self.x.axpy(-1.0, self.dx_vec)
            self.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            fpetsc.assign(self.x, [self.u, self.p])
            if self._normalise_pressure():
                fpetsc.assign([self.u, self.p], self.x)
            inc = self.dx_vec.norm()
            incs.append(inc)
            if picard:
                self.u_n.x.array[:] = self.u.x.array
            if linear:
                converged = True
                break
            if inc <= self.nonlinear_rtol * max(self.x.norm(), 1e-300):
                converged = True
                break
        if not converged:
            raise RuntimeError(f"VANS nonlinear iteration did not converge in {self.nonlinear_max_it} "
                               f"iterations; increments {incs}")
        local = np.array([fem.assemble_scalar(f) for f in self._mass_forms])
        storage, outflow = self.comm.allreduce(local, op=MPI.SUM)
        mass = MassBalance(float(storage), float(outflow), float(storage + outflow), cont)
        return StepInfo(self.t, 0.0, len(incs), its, t_asm, t_sol, mass, incs, res, rhs)

    # =====================================================================================
    # outputs for the coupling and for validation
    # =====================================================================================
    def force_density_terms(self) -> dict[str, Any]:
        """UFL expressions of the fluid → particle force densities (see forms.particle_force_terms)."""
        return forms.particle_force_terms(self.model, self.coefficients, self.u, self.p)

    def force_fields(self, element: tuple[str, int] = ("DG", 0)) -> dict[str, fem.Function]:
        """Interpolate ``grad_p``, ``div_tau`` and ``per_volume`` into vector Functions (compiled once).

        Args:
            element: (family, degree) of the output space (DG0: one value per cell).

        Returns:
            dict name → Function, refreshed from the current (u, p).
        """
        key = f"{element[0]}{element[1]}"
        if key not in self._force_exprs:
            Vf = fem.functionspace(self.mesh, (element[0], element[1], (self.mesh.geometry.dim,)))
            pts = Vf.element.interpolation_points
            terms = self.force_density_terms()
            self._force_exprs[key] = {
                name: (fem.Expression(terms[name], pts), fem.Function(Vf, name=name))
                for name in ("grad_p", "div_tau", "per_volume")
            }
        out = {}
        for name, (expr, fn) in self._force_exprs[key].items():
            fn.interpolate(expr)
            out[name] = fn
        return out

    def boundary_force(self, tag: int | str) -> np.ndarray:
        """Force of the fluid on a no-slip/velocity boundary by the volume-integral method [N] (N/m 2D).

        F_k = −R(u, p; w_k) with w_k = e_k on the facets of ``tag`` and 0 at every other dof, R the
        momentum residual with the pressure term integrated by parts (John 2004, Int. J. Numer. Meth.
        Fluids 44, 777). In model A this is ∮ ε σ n_body ds.
        """
        if isinstance(tag, str):
            if tag not in self.facet_names:
                raise ValueError(f"boundary tag name {tag!r} is unknown; known names: "
                                 f"{sorted(self.facet_names)}")
            tag = self.facet_names[tag]
        if self._force_form is None:
            self._force_form = fem.form(forms.with_quadrature_degrees(forms.force_functional(
                self.model, self.convection, self.coefficients, self.u, self.p, self._force_w,
                self._dx_solve), self.quadrature_degree))
        fdim = self.mesh.topology.dim - 1
        facets = self.facet_tags.find(int(tag))
        out = np.zeros(self.mesh.geometry.dim)
        for k in range(self.mesh.geometry.dim):
            self._force_w.x.array[:] = 0.0
            dofs = fem.locate_dofs_topological(self.V.sub(k), fdim, facets)
            self._force_w.x.array[dofs] = 1.0
            self._force_w.x.scatter_forward()
            out[k] = self.comm.allreduce(fem.assemble_scalar(self._force_form), op=MPI.SUM)
        return out

    def pressure_at(self, points: np.ndarray) -> np.ndarray:
        """Pressure at points (N, 3) [Pa], the same on every rank."""
        from vansfem.vans.pointeval import evaluate

        return evaluate(self.p, points)[:, 0]

    def destroy(self) -> None:
        """Release PETSc objects and the preconditioner registration."""
        preconditioners.unregister(self.prefix)
        for obj in (self.ksp, self.A, self.b, self.x, self.dx_vec, self._r_vec):
            obj.destroy()
        if self._lagged is not None:
            self._lagged.destroy()
        if self._periodic is not None:
            for obj in (self.A_r, self.b_r, self.dx_r):
                if obj is not None:
                    obj.destroy()
            self._periodic.destroy()
        opts = PETSc.Options()
        for key in self.petsc_options:
            name = f"{self.prefix}{key}"
            if opts.hasName(name):
                opts.delValue(name)

    # =====================================================================================
    # checkpoint and restart (vansfem.runs.checkpoint)
    # =====================================================================================
    _STATE_FIELDS = ("u", "p", "u_n", "u_nm1", "eps", "eps_n", "eps_nm1", "beta", "vp", "force")

    def state_dict(self) -> dict[str, Any]:
        """Everything the next :meth:`step` reads, as this rank's arrays and scalars (npz-storable).

        The dof values (owned and ghost) of u, p, their BDF history uⁿ, uⁿ⁻¹, ε at the new level and
        its history εⁿ, εⁿ⁻¹, β, ⟨v⟩_p and f; the time t, the step count, the previous step size Δtⁿ⁻¹
        (the variable-step BDF2 coefficients depend on it; NaN before the first step) and the
        preconditioner-reuse counters. Restored by :meth:`load_state_dict` on the same mesh and
        partition, the next steps are bit-identical. With ``reuse_preconditioner`` and a direct solver
        the values of the matrix the lagged factorisation was computed from are stored too
        (``lagged_matrix_values``, this rank's CSR values): the resumed solver factorises that matrix at
        its first solve, so it continues bit for bit as the uninterrupted run, which the call does not
        disturb. An iterative solver's kept set-up is not stored: the resumed solver builds it afresh at
        its first solve, and so does this one after the call, so both continue identically (a run that
        writes checkpoints then differs from one that does not by the Krylov tolerance of the solves
        after each checkpoint).
        """
        lagged = self.reuse_preconditioner and self._direct and (self._lagged is not None
                                                                  or self._lagged_pending is not None)
        if self.reuse_preconditioner and not lagged:
            self._pc_refresh = True
        out: dict[str, Any] = {f"field.{name}": getattr(self, name).x.array.copy()
                               for name in self._STATE_FIELDS}
        out.update(t=float(self.t), n_steps=int(self.n_steps),
                   dt_prev=float("nan") if self._dt_prev is None else float(self._dt_prev),
                   history_ready=int(self._history_ready),
                   n_preconditioner_setups=int(self.n_preconditioner_setups),
                   pc_fresh_its=-1 if self._pc_fresh_its is None else int(self._pc_fresh_its),
                   pc_refresh=int(self._pc_refresh))
        if lagged:
            pending = self._lagged_pending
            out["lagged_matrix_values"] = (pending if pending is not None
                                           else self._lagged.getValuesCSR()[2]).copy()
        return out

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` of this rank (same mesh, partition and spaces).

        Raises:
            ValueError: a field whose local size differs (another mesh or partition), named.
        """
        from vansfem.vans.io import restore_local_values

        for name in self._STATE_FIELDS:
            restore_local_values(getattr(self, name).x.array, d[f"field.{name}"], "VANS", "solver", name)
        self.t = float(d["t"])
        self.n_steps = int(d["n_steps"])
        dt_prev = float(d["dt_prev"])
        self._dt_prev = None if math.isnan(dt_prev) else dt_prev
        self._history_ready = bool(d["history_ready"])
        self.n_preconditioner_setups = int(d["n_preconditioner_setups"])
        its = int(d["pc_fresh_its"])
        self._pc_fresh_its = None if its < 0 else its
        if "lagged_matrix_values" in d and self.reuse_preconditioner and self._direct:
            # the matrix of the lagged factorisation: the first solve factorises it (_restore_lagged_matrix)
            self._lagged_pending = np.asarray(d["lagged_matrix_values"], dtype=PETSc.ScalarType).copy()
            self._pc_refresh = bool(d["pc_refresh"])
        else:  # no lagged factorisation stored: the first solve after the restore builds a fresh one
            self._lagged_pending = None
            self._pc_refresh = True


def _takes_time(fn: Callable[..., Any]) -> bool:
    import inspect

    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return len([p for p in params.values() if p.default is inspect.Parameter.empty]) >= 2

