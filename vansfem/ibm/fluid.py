"""The fluid of the IBM/DEM microscale model: Navier–Stokes on Taylor–Hood with the penalised forcing.

Equations (seed (1.1)–(1.3), ε ≡ 1, viscosity η, density ρ), written as implemented:

    ρ (∂u/∂t + ∇·(u ⊗ u*)) − ∇·(2η D(u)) + ∇p = ρ g + G + f,     ∇·u = 0,
    f = (ρ/τ) (m_h − α_h u),     m_h = I_h(α ū),

with D(u) the symmetric gradient, G an imposed mean pressure gradient (−∇⟨p⟩, a body force that is
*not* part of the grains' buoyancy), α_h = I_h(α) and m_h the P1 interpolants of the indicator and of
α times the α-weighted rigid velocity (vansfem.ibm.indicator), and τ the penalty time: τ = Δt_f (default) is
(1.3) taken implicitly in u. ∂u/∂t is BDF1 or BDF2 and u* = u^n (BDF1) or 2u^n − u^{n−1} (BDF2) —
an Oseen linearisation in conservative form (the discrete fluid momentum on a periodic box changes only
through f and the body force, so the fluid–grain force balance is exact), one linear solve per step;
``inertia=False`` drops the convection (unsteady Stokes).
`solve_steady` solves the steady penalised Stokes problem (a Brinkman problem inside the grains), used
for the validation against Hasimoto / Zick & Homsy.
``scheme="fractional"`` replaces the monolithic step by a rotational incremental pressure correction
(Guermond, Minev & Shen 2006) with the same forcing, convection and BDF (docs/ibm.md §3); its PETSc
set-up lives in vansfem.ibm.fractional.

Architecture: the fluid is the VANS model of vansfem.vans.forms with ε ≡ 1 (model A), η_eff = η and the
drag β(⟨v⟩_p − u) with β = ρα_h/τ: its forms are `forms.momentum_residual` + `forms.continuity_residual`
(+ `forms.conservative_convection`), split into lhs/rhs. Two IBM choices are made through the
coefficients, not new physics: ⟨v⟩_p = 0 with the explicit part of the penalty, I_h(β ū) = (ρ/τ) m_h,
given as the force density f (with G) — the interpolant of α ū, not the product α_h ū_h, is what makes
(1.4)–(1.5) below exactly additive — and the do-nothing condition on the traction facets as VANS
pressure boundaries with p₀ = 0. What stays here is IBM-specific: the periodic reduction PᵀAP
(vansfem.vans.periodic, a solver option), the fractional-step sub-problems (their velocity operator
assembled term by term from the same VANS residual) and the exact discrete force balance.

Hydrodynamic force and torque on grain j (seed (1.4)–(1.5)), discretely and exactly additive over the
grains: with c = α/Σ_k α_k (the cap of the combination) and the P1 nodal weights a_j(v) = c α_j(v),

    f_j = (ρ/τ) (I_h(a_j V_j) − I_h(a_j) u),  Σ_j f_j = f,
    ∫ f_j dV = (ρ/τ) Σ_v a_j(v) [M_v V_j(x_v) − g_v],      g_v = ∫ φ_v u dV, M_v = ∫ φ_v dV,
    ∫_{V_j} u dV := ∫ I_h(a_j) u dV = Σ_v a_j(v) g_v,
    F_j = ρ d/dt ∫_{V_j} u dV − ∫ f_j dV − ρ V_j^α g,     V_j^α = Σ_v a_j(v) M_v,
    T_j = ρ d/dt ∫_{V_j} r × u dV − ∫ r × f_j dV,          r = x − x_j,

with d/dt a backward difference over the fluid step (the α of step n at the positions of step n).
The vertex moments ∫ φ_v x dV and ∫ φ_v x × u dV make the torque integrals exact as well.
"""

from __future__ import annotations

import dataclasses

import basix.ufl
import dolfinx_solver  # noqa: F401  (must precede dolfinx/petsc4py)
import numpy as np
import ufl
from dolfinx import fem, la, mesh
from mpi4py import MPI
from petsc4py import PETSc

from vansfem.ibm.fractional import SUBPROBLEMS, P2NodalForcing, ReducedKrylovSolver, fractional_options
from vansfem.ibm.indicator import GrainIndicator, InterfaceModel
from vansfem.vans import forms
from vansfem.vans.nullspace import rigid_body_modes
from vansfem.vans.periodic import PeriodicConstraint, PeriodicLinearSolver

__all__ = ["IBMFlow"]

ANDERSON_DEPTH = 10
"""Differences kept by the Anderson mixing of the direct forcing: a window bounds the condition of its
least-squares problem (normal equations), which amplifies the Krylov tolerance of the solves."""


def _pure_fluid(phi):
    """η_eff/η = 1: the IBM fluid is the pure fluid (ε ≡ 1), the grains act through the penalty only."""
    return 1.0


def _pos(name: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} is out of range: allowed (0, inf)")
    return float(value)


class IBMFlow:
    """Penalised Navier–Stokes / Stokes on Taylor–Hood P2–P1 with immersed grains.

    Args:
        msh: the mesh (2D: grains are discs in (x, y); 3D: spheres).
        rho: fluid density ρ [kg/m³].
        eta: dynamic viscosity η [Pa s].
        interface: the α profile (σ, l_c).
        dt: fluid time step Δt_f [s].
        lower, upper: corners of the box [m] (for periodic axes and periodic images of grains).
        periodic: periodic axes (default none).
        noslip: facet indices (entities of dimension tdim − 1) with u = 0.
        velocity_bcs: list of (facets, (gdim,) velocity) with a prescribed uniform velocity.
        gravity: g [m/s²] (gdim,).
        pressure_gradient: G [Pa/m], a uniform body force −∇⟨p⟩ (gdim,).
        inertia: keep ρ (u*·∇)u.
        bdf: 1 or 2.
        penalty_time: τ [s] (default Δt_f).
        combine: "sum" or "union" (vansfem.ibm.indicator).
        petsc_options: monolithic: options of the solve (default MUMPS LU); fractional: a dict of
            option dicts per sub-problem, {"velocity", "pressure", "divergence", "steady"}, each
            overriding `vansfem.ibm.fractional.fractional_options` ("steady": the monolithic
            `solve_steady`).
        prefix: options prefix.
        scheme: "monolithic" (one Taylor–Hood saddle-point solve per step) or "fractional" (the
            rotational incremental pressure correction, docs/ibm.md §3: P2 velocity step, P1 increment,
            P1 projection of ∇·ũ; the diagnostics read the velocity-step field ũ).
        pressure_update: fractional: "rotational" (pⁿ⁺¹ = pⁿ + φ − 2η Π∇·ũ) or "standard" (pⁿ + φ).
        convection: fractional with inertia: "implicit" (Oseen, as the monolithic step) or "explicit"
            (extrapolated, on the right-hand side: a symmetric velocity operator).
        forcing: "penalty" (the implicit Brinkman penalty (ρ/τ)(m_h − α_h u), default) or "direct"
            (fractional only: the direct forcing f = (ρc₀/Δt)(m2 − α2 ũ*) evaluated on the predicted
            velocity, nodal on the P2 dofs, docs/ibm.md §3 "Direct forcing"; τ is then unused).
        forcing_iterations: direct forcing: the largest number k ≥ 1 of forced velocity solves after
            the prediction (k > 1: the multidirect forcing of Breugem 2012).
        forcing_update: direct forcing: the iteration on f, "anderson" (default) or "richardson"
            (`_velocity_direct`).
        forcing_target: direct forcing: the fixed point, "half" (ũ = ū where α2 ≥ ½: the rigid body
            bounded by the α = ½ surface r_½, default), "rigid" (ũ = U on the whole support α2 > 0) or
            "blend" (ũ = U where α2 = 1, the α2-blend of U and the prediction across the shell);
            "rigid" with "richardson" is the multidirect forcing of the first version.
        forcing_tol: direct forcing: stop the iterations once the residual on the forced nodes is
            ≤ forcing_tol · max |U| there (0: always k solves).
        rate_velocity: direct forcing: the velocity of the rate term ρ d/dt ∫_{V_j} u of (1.4)–(1.5),
            "solenoidal" (default: u^k = ũ^k − Δt/(ρc₀^k)∇φ^k, the end-of-step velocity of every level, so
            that F_j carries the pressure of the new level) or "predicted" (ũ^k, the velocity-step field;
            the first version, whose rate term adds the step-to-step change of the pressure increment's
            force, (1/c₀)Δ∫_{V_j}∇φ, and makes a resting packed column unstable, docs/ibm.md §3).
        forcing_blend: direct forcing: end the step with one more forcing pass applied pointwise,
            ũ ← ũ + Δt Δf/(ρc₀) = (1 − α2) ũ + m2 (Uhlmann's update without a re-solve: ũ = U exactly
            where α2 = 1, the balance stays exact, the viscous term sees the ũ before the pass).
    """

    def __init__(self, msh: mesh.Mesh, rho: float, eta: float, interface: InterfaceModel, dt: float,
                 lower=None, upper=None, periodic=None, noslip=None, velocity_bcs=(),
                 gravity=None, pressure_gradient=None, inertia: bool = True, bdf: int = 2,
                 penalty_time: float | None = None, combine: str = "sum",
                 petsc_options: dict | None = None, prefix: str = "ibm_", scheme: str = "monolithic",
                 pressure_update: str = "rotational", convection: str = "implicit",
                 forcing: str = "penalty", forcing_iterations: int = 1, forcing_blend: bool = False,
                 forcing_update: str = "anderson", forcing_target: str = "half",
                 forcing_tol: float = 0.0, rate_velocity: str = "solenoidal") -> None:
        if scheme not in ("monolithic", "fractional"):
            raise ValueError(f"scheme = {scheme!r} is out of range: allowed 'monolithic' or 'fractional'")
        if pressure_update not in ("rotational", "standard"):
            raise ValueError(f"pressure_update = {pressure_update!r} is out of range: allowed "
                             "'rotational' or 'standard'")
        if convection not in ("implicit", "explicit") or (convection == "explicit"
                                                          and scheme != "fractional"):
            raise ValueError(f"convection = {convection!r} is out of range: allowed 'implicit', or "
                             "'explicit' with scheme='fractional'")
        if forcing not in ("penalty", "direct") or (forcing == "direct" and scheme != "fractional"):
            raise ValueError(f"forcing = {forcing!r} is out of range: allowed 'penalty', or 'direct' with "
                             "scheme='fractional'")
        if (isinstance(forcing_iterations, bool) or int(forcing_iterations) != forcing_iterations
                or forcing_iterations < 1):
            raise ValueError(f"forcing_iterations = {forcing_iterations!r} is out of range: allowed "
                             "integers >= 1")
        if forcing_update not in ("anderson", "richardson"):
            raise ValueError(f"forcing_update = {forcing_update!r} is out of range: allowed 'anderson' or "
                             "'richardson'")
        if forcing_target not in ("rigid", "blend", "half"):
            raise ValueError(f"forcing_target = {forcing_target!r} is out of range: allowed 'rigid', "
                             "'blend' or 'half'")
        self.forcing_target = forcing_target
        if rate_velocity not in ("solenoidal", "predicted"):
            raise ValueError(f"rate_velocity = {rate_velocity!r} is out of range: allowed 'solenoidal' or "
                             "'predicted'")
        self.rate_velocity = rate_velocity
        if not (np.isfinite(forcing_tol) and 0.0 <= forcing_tol < 1.0):
            raise ValueError(f"forcing_tol = {forcing_tol!r} is out of range: allowed [0, 1)")
        self.forcing_update = forcing_update
        self.forcing_tol = float(forcing_tol)
        self.forcing = forcing
        self.forcing_iterations = int(forcing_iterations)
        self.forcing_blend = bool(forcing_blend)
        self.scheme = scheme
        self.pressure_update = pressure_update
        self.convection = convection
        self.rho = _pos("rho", rho)
        self.eta = _pos("eta", eta)
        self.dt = _pos("dt", dt)
        self.tau = self.dt if penalty_time is None else _pos("penalty_time", penalty_time)
        if bdf not in (1, 2):
            raise ValueError(f"bdf = {bdf!r} is out of range: allowed 1 or 2")
        self.bdf = bdf
        self.inertia = bool(inertia)
        self.msh = msh
        comm = msh.comm
        self.comm = comm
        gdim = msh.geometry.dim
        self.gdim = gdim
        tdim = msh.topology.dim
        xg = msh.geometry.x
        lo_box = np.array(xg.min(axis=0) if xg.shape[0] else np.full(3, np.inf), dtype=float)
        hi_box = np.array(xg.max(axis=0) if xg.shape[0] else np.full(3, -np.inf), dtype=float)
        comm.Allreduce(MPI.IN_PLACE, lo_box, op=MPI.MIN)
        comm.Allreduce(MPI.IN_PLACE, hi_box, op=MPI.MAX)
        lower = lo_box if lower is None else np.concatenate([np.asarray(lower, float),
                                                            np.zeros(3)])[:3]
        upper = hi_box if upper is None else np.concatenate([np.asarray(upper, float), np.ones(3)])[:3]
        periodic = tuple(bool(p) for p in (periodic or ()))
        periodic = (periodic + (False, False, False))[:3]
        if gdim == 2 and periodic[2]:
            raise ValueError("periodic = (.., .., True) is out of range for a 2D mesh: z is not an axis")
        self.lower, self.upper, self.periodic = np.asarray(lower, float), np.asarray(upper, float), periodic
        g = np.zeros(gdim) if gravity is None else np.asarray(gravity, float).reshape(-1)
        G = np.zeros(gdim) if pressure_gradient is None else np.asarray(pressure_gradient, float).reshape(-1)
        if g.shape[0] != gdim or G.shape[0] != gdim:
            raise ValueError(f"gravity = {g} and pressure_gradient = {G} must have {gdim} components")
        self.g, self.G = g, G
        self.interface = interface

        cell = msh.basix_cell()
        P2 = basix.ufl.element("Lagrange", cell, 2, shape=(gdim,))
        P1 = basix.ufl.element("Lagrange", cell, 1)
        self.W = fem.functionspace(msh, basix.ufl.mixed_element([P2, P1]))
        self.V, self._v_map = self.W.sub(0).collapse()
        self.Q, self._q_map = self.W.sub(1).collapse()
        self.S1 = fem.functionspace(msh, ("Lagrange", 1))               # α
        self.V1 = fem.functionspace(msh, ("Lagrange", 1, (gdim,)))      # m = α ū
        pts = self.S1.tabulate_dof_coordinates()
        if not np.array_equal(pts, self.V1.tabulate_dof_coordinates()):
            raise RuntimeError("scalar and vector P1 spaces do not share their node numbering")
        self._n1_owned = self.S1.dofmap.index_map.size_local
        self._owned1 = np.arange(pts.shape[0]) < self._n1_owned
        self.indicator = GrainIndicator(pts, interface, self.lower, self.upper, periodic, combine)

        self.alpha = fem.Function(self.S1, name="alpha")
        self.momentum = fem.Function(self.V1, name="alpha_ubar")
        self.w = fem.Function(self.W)             # (u, p) at t^{n+1}
        self.u_n = fem.Function(self.V)
        self.u_nm1 = fem.Function(self.V)
        self._steps = 0

        # boundary conditions
        fdim = tdim - 1
        msh.topology.create_connectivity(fdim, tdim)
        self.bcs = []
        self._zero = fem.Function(self.V)
        if noslip is not None and comm.allreduce(len(noslip)) > 0:
            dofs = fem.locate_dofs_topological((self.W.sub(0), self.V), fdim, np.asarray(noslip, np.int32))
            self.bcs.append(fem.dirichletbc(self._zero, dofs, self.W.sub(0)))
        self._bc_funcs = []
        self._bc_facets = [] if noslip is None else [np.asarray(noslip, np.int32)]
        for facets, value in velocity_bcs:
            val = np.asarray(value, float).reshape(-1)
            if val.shape[0] != gdim:
                raise ValueError(f"velocity_bcs value = {val} must have {gdim} components")
            f = fem.Function(self.V)
            f.interpolate(lambda x, val=val: np.tile(val[:, None], (1, x.shape[1])))
            self._bc_funcs.append(f)
            self._bc_facets.append(np.asarray(facets, np.int32))
            dofs = fem.locate_dofs_topological((self.W.sub(0), self.V), fdim, np.asarray(facets, np.int32))
            self.bcs.append(fem.dirichletbc(f, dofs, self.W.sub(0)))
        has_dirichlet = comm.allreduce(sum(len(b.dof_indices()[0]) for b in self.bcs)) > 0
        # the fractional scheme needs the mixed-space constraint only for `solve_steady` (built there)
        self.constraint = (PeriodicConstraint(self.W, self.lower, self.upper, periodic)
                           if any(periodic) and scheme == "monolithic" else None)

        # forms: the VANS residual of vansfem.vans.forms with ε = 1 (model A), β = ρα/τ, ⟨v⟩_p = 0 and the
        # explicit part of the penalty, I_h(β ū) = (ρ/τ) m_h, with G as the force density f
        u, p = ufl.TrialFunctions(self.W)
        v, q = ufl.TestFunctions(self.W)
        lam = fem.Constant(msh, PETSc.ScalarType(self.rho / self.tau))
        self._lam = lam
        self._traction = self._traction_facets()
        self._dx = ufl.Measure("dx", domain=msh)
        self._pressure_boundaries = self._traction_boundaries()
        self.coefficients = self._vans_coefficients(g, G)
        c_steady = dataclasses.replace(self.coefficients, inv_dt=0.0)        # steady: no storage, no ∂ε/∂t
        F_st = (forms.momentum_residual("A", "none", c_steady, u, p, v, self._dx, self._pressure_boundaries)
                + forms.continuity_residual(c_steady, u, q, self._dx))
        F_tr = (forms.momentum_residual("A", "none", self.coefficients, u, p, v, self._dx,
                                        self._pressure_boundaries)
                + forms.continuity_residual(self.coefficients, u, q, self._dx))
        if self.inertia:
            # the Oseen step in conservative form: tested with a constant it vanishes on a periodic box, so
            # the discrete fluid momentum changes only through the forcing and the body force (exact balance)
            F_tr += forms.conservative_convection(self.coefficients, u, v, self._dx)
        a_st, L_st = ufl.lhs(F_st), ufl.rhs(F_st)
        a_tr, L_tr = ufl.lhs(F_tr), ufl.rhs(F_tr)
        # pressure null space when no traction boundary exists (closed or periodic)
        n = (self.W.dofmap.index_map.size_local + self.W.dofmap.index_map.num_ghosts) * self.W.dofmap.bs
        pmask = np.zeros(n, bool)
        pmask[np.asarray(self._q_map).reshape(-1)] = True
        self._pmask = pmask
        masks = [pmask]
        self._fully_periodic = all(periodic[:gdim]) and not has_dirichlet
        self._solver_args = {"steady": (a_st, L_st), "step": (a_tr, L_tr)}
        steady_opts = (petsc_options or {}).get("steady") if scheme == "fractional" else petsc_options
        self._solver_opts = (steady_opts, prefix, masks)
        self._solvers: dict[str, PeriodicLinearSolver] = {}
        # vertex integrals: M_v, ∫ φ_v x, and the per-step g_v = ∫ φ_v u, k_v = ∫ φ_v x × u
        x = ufl.SpatialCoordinate(msh)
        s1 = ufl.TestFunction(self.S1)
        v1 = ufl.TestFunction(self.V1)
        self._M = self._vertex_vector(fem.form(s1 * ufl.dx), self.S1)
        self._X = self._vertex_vector(fem.form(ufl.inner(x, v1) * ufl.dx), self.V1).reshape(-1, gdim)
        uh = self.w.sub(0)
        self._g_form = fem.form(ufl.inner(uh, v1) * ufl.dx)
        if gdim == 3:
            self._k_form = fem.form(ufl.inner(ufl.cross(x, uh), v1) * ufl.dx)
        else:
            self._k_form = fem.form((x[0] * uh[1] - x[1] * uh[0]) * s1 * ufl.dx)
        # time level → (∫_{V_j} u, ∫_{V_j} r × u) with the α and u of that level
        self._I_hist: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._bdf_used = 1
        self._placed = False
        self.x_grains = np.zeros((0, 3))
        self._vol_alpha = np.zeros(0)
        self.iterations: dict[str, int] = {}
        if scheme == "fractional":
            self._setup_fractional(petsc_options, prefix)

    # ------------------------------------------------------------------------------------------------
    def _vertex_vector(self, form, space) -> np.ndarray:
        b = fem.assemble_vector(form)
        b.scatter_reverse(la.InsertMode.add)
        b.scatter_forward()
        return b.array.copy()

    def _solver(self, kind: str) -> PeriodicLinearSolver:
        if kind not in self._solvers:
            if self.constraint is None and any(self.periodic):
                self.constraint = PeriodicConstraint(self.W, self.lower, self.upper, self.periodic)
            a, L = self._solver_args[kind]
            opts, prefix, masks = self._solver_opts
            self._solvers[kind] = PeriodicLinearSolver(a, L, self.constraint, self.bcs, opts,
                                                       prefix + kind + "_", masks)
        return self._solvers[kind]

    # -- the VANS forms with ε = 1 -------------------------------------------------------------------
    def _traction_facets(self) -> np.ndarray:
        """Exterior facets neither on a periodic face nor Dirichlet: the traction (do-nothing) boundary."""
        msh, gdim = self.msh, self.gdim
        fdim = msh.topology.dim - 1
        ext = mesh.exterior_facet_indices(msh.topology)
        mid = mesh.compute_midpoints(msh, fdim, ext) if ext.size else np.zeros((0, 3))
        free = np.ones(ext.shape[0], bool)
        tol = 1e-8 * float(np.linalg.norm(self.upper[:gdim] - self.lower[:gdim]))
        for k in range(gdim):
            if self.periodic[k]:
                free &= ~(np.abs(mid[:, k] - self.lower[k]) < tol)
                free &= ~(np.abs(mid[:, k] - self.upper[k]) < tol)
        if self._bc_facets:
            free &= ~np.isin(ext, np.concatenate(self._bc_facets))
        traction = ext[free].astype(np.int32)
        self._has_traction = self.comm.allreduce(int(traction.size)) > 0
        return traction

    def _traction_boundaries(self) -> list:
        """The VANS prescribed-pressure boundaries [(ds, p₀ = 0)] on the traction facets (or none).

        With them the gradient-form pressure term ∫ ∇p·v − ∮ p v·n of the VANS residual is −∫ p ∇·v, the
        do-nothing condition (−pI + 2ηD(u))·n = 0; on periodic faces and Dirichlet facets nothing is
        needed (the face terms cancel in the reduction, or v = 0).
        """
        if not self._has_traction:
            return []
        fdim = self.msh.topology.dim - 1
        tags = mesh.meshtags(self.msh, fdim, self._traction, np.ones(self._traction.size, np.int32))
        return [(ufl.Measure("ds", domain=self.msh, subdomain_data=tags)(1), 0.0)]

    def _vans_coefficients(self, g: np.ndarray, G: np.ndarray) -> forms.VANSCoefficients:
        """The VANS coefficients of the IBM fluid: ε ≡ 1, η_eff = η, β = λ α_h, ⟨v⟩_p = 0, f = λ m_h + G.

        λ = ρ/τ. The penalty λ(m_h − α_h u) is the VANS drag β(⟨v⟩_p − u) with its implicit part −β u and
        its explicit part I_h(β ū) = λ m_h given as the force density: the P1 interpolant of α ū rather
        than the product α_h ū_h is what makes the grain forces (1.4)–(1.5) exactly additive. The BDF
        (a0, a1, a2) and extrapolation (e0, e1) coefficients are Constants set by `step`.
        """
        msh, gdim = self.msh, self.gdim

        def const(x):
            return fem.Constant(msh, PETSc.ScalarType(x))

        self._a0, self._a1, self._a2 = const(1.0), const(-1.0), const(0.0)
        self._e0, self._e1 = const(1.0), const(0.0)
        self._G_const = const(tuple(G))
        return forms.VANSCoefficients(
            rho=self.rho, eta=self.eta, g=const(tuple(g)), eps=1.0, eps_n=1.0, eps_nm1=1.0,
            beta=self._lam * self.alpha, vp=ufl.zero(gdim), f=self._lam * self.momentum + self._G_const,
            u_n=self.u_n, u_nm1=self.u_nm1, inv_dt=1.0 / self.dt, a0=self._a0, a1=self._a1, a2=self._a2,
            e0=self._e0, e1=self._e1, viscosity=_pure_fluid)

    def _vans_term(self, u, v, dx: ufl.Measure, **others) -> ufl.Form:
        """One term of the VANS momentum operator: the lhs of the residual with ``others`` replaced.

        E.g. rho=0, eta=0 leaves the drag β u·v; rho=0, beta=0 the viscous term; rho = inv_dt = a0 = 1,
        eta = beta = 0 the mass u·v. The fractional velocity step assembles them separately.
        """
        c = dataclasses.replace(self.coefficients, **others)
        p0 = fem.Constant(self.msh, PETSc.ScalarType(0.0))
        return ufl.lhs(forms.momentum_residual("A", "none", c, u, p0, v, dx))

    # -- fractional step (pressure correction) --------------------------------------------------------
    def _setup_fractional(self, petsc_options: dict | None, prefix: str) -> None:
        """Forms and solvers of the rotational incremental pressure correction (docs/ibm.md §3)."""
        msh, V, Q, comm, gdim = self.msh, self.V, self.Q, self.comm, self.gdim
        fdim = msh.topology.dim - 1
        user = dict(petsc_options or {})
        allowed = (*SUBPROBLEMS, "steady")
        for k, val in user.items():
            if k not in allowed or not isinstance(val, dict):
                raise ValueError(f"petsc_options[{k!r}] is out of range for scheme='fractional': allowed "
                                 f"keys {allowed}, each an options dict")
        explicit = self.inertia and self.convection == "explicit"
        opts = fractional_options(symmetric=not self.inertia or explicit,
                                  overrides={k: user[k] for k in SUBPROBLEMS if k in user})
        # Dirichlet velocity on the collapsed V, as in the monolithic solve
        bcs_v = []
        funcs = [self._zero] * (len(self._bc_facets) - len(self._bc_funcs)) + self._bc_funcs
        for facets, f in zip(self._bc_facets, funcs, strict=True):
            if comm.allreduce(len(facets)) > 0:
                bcs_v.append(fem.dirichletbc(f, fem.locate_dofs_topological(V, fdim, facets)))
        # a traction (do-nothing) boundary: φ = 0 there
        traction = self._traction
        bcs_p = []
        if self._has_traction:
            dofs_p = fem.locate_dofs_topological(Q, fdim, traction)
            bcs_p.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs_p, Q))
        cV = PeriodicConstraint(V, self.lower, self.upper, self.periodic) if any(self.periodic) else None
        cQ = PeriodicConstraint(Q, self.lower, self.upper, self.periodic) if any(self.periodic) else None
        self._bcs_p, self._cQ = bcs_p, cQ

        self._ut = fem.Function(V, name="u_tilde")       # ũ^{n+1}, the field the penalty acts on
        self._p = fem.Function(Q, name="p")              # p^{n+1}
        self._p_star = fem.Function(Q)                   # p^n + extrapolated increments (BDF history)
        self._phi = fem.Function(Q)                      # φ^{n+1}
        self._div = fem.Function(Q)                      # Π_{P1} ∇·ũ^{n+1}
        nq = self._p.x.array.shape[0]
        self._phi_hist = [(np.zeros(nq), 1.0), (np.zeros(nq), 1.0)]   # (φ^k, c0 of step k), k = n, n−1
        if self.forcing == "direct":
            # ∫ φ_v ∇φ, ∫ φ_v x × ∇φ: the projection's share of ∫_{V_j} u, ∫_{V_j} r × u (rate term)
            x = ufl.SpatialCoordinate(msh)
            v1 = ufl.TestFunction(self.V1)
            gp = ufl.grad(self._phi)
            self._gphi_form = fem.form(ufl.inner(gp, v1) * ufl.dx)
            self._kphi_form = fem.form(ufl.inner(ufl.cross(x, gp), v1) * ufl.dx if gdim == 3 else
                                       (x[0] * gp[1] - x[1] * gp[0]) * ufl.TestFunction(self.S1) * ufl.dx)
        # p^0: the hydrostatic balance of ρg + G along the non-periodic axes (the fluid at rest)
        fvec = np.where(np.array(self.periodic[:gdim]), 0.0, self.rho * self.g + self.G)
        if np.any(fvec != 0):
            lo = self.lower[:gdim]
            self._p.interpolate(lambda y: fvec @ (y[:gdim] - lo[:, None]))
            if self._has_traction:
                # p = 0 on the traction boundary (the do-nothing condition of the monolithic form)
                own = dofs_p[dofs_p < Q.dofmap.index_map.size_local]
                tot = comm.allreduce(np.array([self._p.x.array[own].sum(), own.size]), op=MPI.SUM)
                self._p.x.array[:] -= tot[0] / tot[1]
        self._chi = 2.0 * self.eta if self.pressure_update == "rotational" else 0.0

        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        c, dx = self.coefficients, self._dx
        if self.forcing == "direct":
            self._setup_direct(u, v, opts, bcs_v, cV, prefix, explicit)
            return
        # the velocity step is the monolithic momentum equation with the pressure lagged (p = p*); its
        # operator A_v = (ρ a0/Δt) M + K (assembled once) + the penalty and convection (reassembled each
        # step) takes each term from the same VANS residual
        m_v = self._vans_term(u, v, dx, rho=1.0, inv_dt=1.0, a0=1.0, eta=0.0, beta=0.0)
        k_v = self._vans_term(u, v, dx, rho=0.0, beta=0.0)
        self._penalty_form = lambda dx_: self._vans_term(u, v, dx_, rho=0.0, eta=0.0)
        a_v = self._penalty_form(dx)
        if self.inertia and not explicit:
            a_v += forms.conservative_convection(c, u, v, dx)
        F_v = forms.momentum_residual("A", "none", c, u, self._p_star, v, dx, self._pressure_boundaries)
        if explicit:
            # extrapolated u* ⊗ u* on the right-hand side (conservative: ∫ of it against a constant is 0)
            u_adv = forms.extrapolated_velocity(c)
            F_v += forms.conservative_convection(c, u_adv, v, dx, advecting=u_adv)
        L_v = ufl.rhs(F_v)
        # with the penalty the only varying part, it is integrated over the cells where α > 0 only
        self._penalty_cells: np.ndarray | None = np.zeros(0, np.int32) if not (
            self.inertia and not explicit) else None
        self._frac = {
            "velocity": ReducedKrylovSolver(fem.form(a_v), fem.form(L_v), cV, bcs_v, opts["velocity"],
                                            prefix + "velocity_",
                                            near_nullspace=rigid_body_modes(V, orthonormal=False),
                                            block_size=gdim, fixed=[fem.form(m_v), fem.form(k_v)]),
        }
        self._setup_projection(opts, bcs_p, cQ, prefix)

    def _setup_projection(self, opts: dict, bcs_p: list, cQ, prefix: str) -> None:
        """The increment (P1 Laplacian) and divergence-projection (P1 mass) solvers, both constant."""
        Q = self.Q
        ph, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
        a_p = ufl.inner(ufl.grad(ph), ufl.grad(q)) * ufl.dx
        L_p = -(self.rho / self.dt) * self._a0 * ufl.div(self._ut) * q * ufl.dx
        a_d = ph * q * ufl.dx
        L_d = ufl.div(self._ut) * q * ufl.dx
        self._frac["pressure"] = ReducedKrylovSolver(fem.form(a_p), fem.form(L_p), cQ, bcs_p,
                                                     opts["pressure"], prefix + "pressure_",
                                                     constant_nullspace=not self._has_traction)
        if self._chi > 0:
            self._frac["divergence"] = ReducedKrylovSolver(fem.form(a_d), fem.form(L_d), cQ, [],
                                                           opts["divergence"], prefix + "divergence_")
        self._write_state()

    def _setup_direct(self, u, v, opts: dict, bcs_v: list, cV, prefix: str, explicit: bool) -> None:
        """The velocity step of the direct forcing: no penalty in the operator, f_h as a source.

        Operator (ρc₀/Δt) M + K [+ Oseen convection]: with explicit (or no) convection it is constant —
        M and K are assembled once, the reduced matrix changes only with c₀ (BDF1 → BDF2, once), so the
        GAMG set-up is made once per run; with the Oseen term it is reassembled once per step and shared
        by the prediction and the k forced solves.
        """
        V, gdim, dx = self.V, self.gdim, self._dx
        self._fd = fem.Function(V, name="f_direct")      # f_h, nodal on the P2 dofs [N/m³]
        # the VANS coefficients with β = 0 (no implicit drag) and f = f_h + G
        c = dataclasses.replace(self.coefficients, beta=0.0, f=self._fd + self._G_const)
        self.coefficients_direct = c
        m_v = self._vans_term(u, v, dx, rho=1.0, inv_dt=1.0, a0=1.0, eta=0.0, beta=0.0)
        k_v = self._vans_term(u, v, dx, rho=0.0, beta=0.0)
        F_v = forms.momentum_residual("A", "none", c, u, self._p_star, v, dx, self._pressure_boundaries)
        if explicit:
            u_adv = forms.extrapolated_velocity(c)
            F_v += forms.conservative_convection(c, u_adv, v, dx, advecting=u_adv)
        L_v = ufl.rhs(F_v)
        self._direct_constant = not (self.inertia and not explicit)
        if self._direct_constant:
            a_v, fixed = k_v, [fem.form(m_v)]
        else:
            a_v, fixed = forms.conservative_convection(c, u, v, dx), [fem.form(m_v), fem.form(k_v)]
        self._penalty_cells = None
        self._nodal = P2NodalForcing(V, self.S1)
        n2 = self._nodal.n2
        self._alpha2 = np.zeros(n2)
        self._m2 = np.zeros((n2, gdim))
        # the velocity dofs the forcing may act on: all but the Dirichlet ones (unrolled indices)
        self._forcing_free = np.ones(n2 * gdim, bool)
        for bc in bcs_v:
            self._forcing_free[bc.dof_indices()[0]] = False
        self.slip_history: list[float] = []
        self._frac = {
            "velocity": ReducedKrylovSolver(fem.form(a_v), fem.form(L_v), cV, bcs_v, opts["velocity"],
                                            prefix + "velocity_",
                                            near_nullspace=rigid_body_modes(V, orthonormal=False),
                                            block_size=gdim, fixed=fixed),
        }
        self._velocity_assemblies = 0
        self._setup_projection(opts, self._bcs_p, self._cQ, prefix)

    def _write_state(self) -> None:
        """Copy ũ and p of the fractional scheme into the mixed w that the diagnostics read."""
        self.w.x.array[np.asarray(self._v_map).reshape(-1)] = self._ut.x.array
        self.w.x.array[np.asarray(self._q_map).reshape(-1)] = self._p.x.array

    def _step_fractional(self) -> None:
        c0, c1, c2 = (float(self._a0.value), -float(self._a1.value), -float(self._a2.value))
        (phi_n, c0_n), (phi_nm1, c0_nm1) = self._phi_hist
        # the BDF history in terms of u^k = ũ^k − Δt/(ρ c0^k) ∇φ^k moves the φ^k into the pressure
        self._p_star.x.array[:] = self._p.x.array + (c1 / c0_n) * phi_n + (c2 / c0_nm1) * phi_nm1
        s = self._frac
        if self.forcing == "direct":
            it = self._velocity_direct(c0)
        else:
            if self._penalty_cells is not None:
                self._restrict_penalty()
            it = {"velocity": s["velocity"].solve(self._ut, reassemble_matrix=True,
                                                  scales=(self.rho * c0 / self.dt, 1.0))}
        # projection: ∫ ∇φ·∇q = −(ρ c0/Δt) ∫ (∇·ũ) q, u^{n+1} = ũ − Δt/(ρ c0) ∇φ is solenoidal
        it["pressure"] = s["pressure"].solve(self._phi)
        p_new = self._p.x.array + self._phi.x.array
        if self._chi > 0:
            # rotational update (Guermond, Minev & Shen 2006, §3.4) for −∇·(2η D(u)):
            # −∇·(2η D(ũ)) = η ∇×∇×ũ − 2η ∇(∇·ũ), so p^{n+1} = p^n + φ − 2η Π(∇·ũ)
            it["divergence"] = s["divergence"].solve(self._div)
            p_new = p_new - self._chi * self._div.x.array
        self._p.x.array[:] = p_new
        self._phi_hist = [(self._phi.x.array.copy(), c0), (phi_n, c0_n)]
        self.iterations = it
        self.u_nm1.x.array[:] = self.u_n.x.array
        self.u_n.x.array[:] = self._ut.x.array
        self._write_state()

    def _velocity_direct(self, c0: float) -> dict[str, int]:
        """Prediction ũ* without forcing, then up to k forced solves of the velocity step (iterating on f).

        λ = ρc₀/Δt (Δt/c₀ is the step BDF takes). The first pass is Uhlmann's (2005) direct forcing from
        the prediction, f¹ = λ(m2 − α2 ũ*): where α2 = 1 it makes ũ* + f/λ the rigid motion U = m2.
        Solving the velocity step with f as a source spreads f through M and K, so ũ¹ ≠ U; the further
        passes iterate f^{l+1} = G(f^l) = f^l + λ r(ũ^l) (multidirect forcing, Breugem 2012, §2.3) on the
        residual r of ``forcing_target`` (χ: the velocity dofs with α2 > 0 that are not Dirichlet):

        * "half" (default): χ the dofs with α2 ≥ ½, r = χ (ū − ũ), ū = m2/α2 the α-weighted rigid velocity
          at the node: a rigid body bounded by the α = ½ surface (r_½ = R for R_o, R − σ for R_i, the
          seed's definitions), the diffuse shell outside it left free;
        * "rigid": r = χ (m2 − α2 ũ), the α2-weighted update of Breugem's multidirect
          forcing; its fixed point is ũ = U on the whole support α2 > 0 (rigid up to R + l_c), and the
          shell nodes, updated with weight α2 ≪ 1, converge slowly without acceleration;
        * "blend": r = χ (t − ũ), t = m2 + (1 − α2) ũ*: the seed's α u_p + (1 − α) u_f after the
          viscous step — ũ = U where α2 = 1 and the blend of U and the unforced ũ* across the shell
          (over many steps the shell acts as a penalty of time ≈ Δt(1 − α)/α: porous at small Λ).

        ``forcing_update="anderson"`` mixes all previous iterates (Anderson acceleration; for an affine
        map it is GMRES on f, Walker & Ni 2011) and, with k ≥ 2, starts from the last step's f; the
        first pass is always Uhlmann's f¹ = λ(m2 − α2 ũ*).

        Stops after k passes or when max_χ |r| ≤ forcing_tol · max_χ |U|.
        """
        sv = self._frac["velocity"]
        scales = (self.rho * c0 / self.dt,) if self._direct_constant else (self.rho * c0 / self.dt, 1.0)
        reassemble = (not self._direct_constant) or sv.Ar is None or list(scales) != sv.scales
        if reassemble:
            sv.assemble_matrix(scales)
            self._velocity_assemblies += 1
        lam = self.rho * c0 / self.dt
        gdim, n_own = self.gdim, self._nodal.n2_owned * self.gdim

        fd = self._fd.x.array
        ut = self._ut.x.array
        f_prev = fd.copy()
        fd[:] = 0.0
        its = [sv.solve(self._ut)]
        a2 = np.repeat(self._alpha2, gdim)
        m2 = self._m2.reshape(-1)
        kind = self.forcing_target
        chi = ((a2 >= 0.5) if kind == "half" else (a2 > 0)) & self._forcing_free
        if kind == "blend":
            target = np.where(chi, m2 + (1.0 - a2) * ut, 0.0)
        elif kind == "half":
            target = np.divide(m2, a2, out=np.zeros_like(m2), where=chi)     # ū at the node
        weighted = kind == "rigid"

        def residual() -> np.ndarray:
            if weighted:
                return np.where(chi, m2 - a2 * ut, 0.0)
            return np.where(chi, target - ut, 0.0)

        def gdot(a: np.ndarray, b: np.ndarray) -> float:
            return self.comm.allreduce(float(a[:n_own] @ b[:n_own]), op=MPI.SUM)

        def gmax(a: np.ndarray) -> float:
            v = np.linalg.norm(a[:n_own].reshape(-1, gdim)[chi[:n_own:gdim]], axis=1)
            return self.comm.allreduce(float(np.max(v, initial=0.0)), op=MPI.MAX)

        u_scale = gmax(m2)
        r = residual()
        f = fd.copy()
        hist_r: list[np.ndarray] = []      # the last ANDERSON_DEPTH + 1 iterates
        hist_g: list[np.ndarray] = []
        warm = self.forcing_update == "anderson" and self.forcing_iterations > 1 and self.comm.allreduce(
            bool(np.any(f_prev[:n_own] != 0)), op=MPI.LOR)
        for it in range(self.forcing_iterations):
            if self.forcing_tol > 0 and gmax(r) <= self.forcing_tol * u_scale:
                break
            g = f + lam * r
            f_new = g
            if it == 0 and warm:
                # the forcing of the last step as the first iterate (Anderson is a secant method: any
                # sequence of iterates f_j with their G(f_j) will do)
                f_new = np.where(chi, f_prev, 0.0)
            elif self.forcing_update == "anderson" and hist_r:
                # min_γ |r − Σ γ_j Δr_j|, f ← g − Σ γ_j Δg_j (Δ: differences of consecutive iterates)
                dR = [hist_r[j + 1] - hist_r[j] for j in range(len(hist_r) - 1)] + [r - hist_r[-1]]
                dG = [hist_g[j + 1] - hist_g[j] for j in range(len(hist_g) - 1)] + [g - hist_g[-1]]
                A = np.array([[gdot(a, b) for b in dR] for a in dR])
                rhs = np.array([gdot(a, r) for a in dR])
                gam = np.linalg.lstsq(A, rhs, rcond=1e-13)[0]
                f_new = g - sum(gj * dg for gj, dg in zip(gam, dG, strict=True))
            hist_r = (hist_r + [r])[-(ANDERSON_DEPTH + 1):]
            hist_g = (hist_g + [g])[-(ANDERSON_DEPTH + 1):]
            f = f_new
            fd[:] = f
            its.append(sv.solve(self._ut))
            r = residual()
        if self.forcing_blend:
            # one more pass, pointwise: Δf = λ r, ũ += Δt Δf/(ρc₀) (its ∫ is Δt ∫Δf_h/(ρc₀) exactly)
            ut[:] = ut + r
            fd[:] = fd + lam * r
        self.slip_history.append(self.interior_slip())
        return {"velocity": int(sum(its)), "velocity_solves": len(its)}

    def interior_slip(self) -> float:
        """Direct forcing: max |ũ − U| over the P2 nodes with α2 = 1, over the largest |U| there [-].

        U = m2 is the rigid velocity at the node; 0 when no node has α2 = 1 or U = 0 there.
        """
        if self.forcing != "direct":
            raise ValueError("interior_slip is defined for forcing = 'direct' only")
        n = self._nodal.n2_owned
        inside = self._alpha2[:n] >= 1.0 - 1e-12
        u = self._ut.x.array.reshape(-1, self.gdim)[:n][inside]
        U = self._m2[:n][inside]
        err = self.comm.allreduce(float(np.max(np.linalg.norm(u - U, axis=1), initial=0.0)), op=MPI.MAX)
        ref = self.comm.allreduce(float(np.max(np.linalg.norm(U, axis=1), initial=0.0)), op=MPI.MAX)
        return err / ref if ref > 0 else 0.0

    def _restrict_penalty(self) -> None:
        """Integrate the penalty over the owned cells with α > 0 at a vertex (a new form if they changed)."""
        tdim = self.msh.topology.dim
        n_cells = self.msh.topology.index_map(tdim).size_local
        dofs = self.S1.dofmap.list[:n_cells]
        cells = np.flatnonzero(np.any(self.alpha.x.array[dofs] > 0, axis=1)).astype(np.int32)
        # fem.form is collective (JIT): rebuild on every rank when any rank's cells changed
        if not self.comm.allreduce(not np.array_equal(cells, self._penalty_cells), op=MPI.LOR):
            return
        self._penalty_cells = cells
        dx = ufl.Measure("dx", domain=self.msh, subdomain_data=[(1, cells)])
        self._frac["velocity"].set_form(fem.form(self._penalty_form(dx(1))))

    def solver_seconds(self) -> dict[str, dict[str, float]]:
        """Accumulated wall time per sub-problem of the fractional scheme (max over ranks) [s].

        {"velocity": {"assemble", "reduce", "solve"}, "pressure": {...}, "divergence": {...}}; empty for
        the monolithic scheme.
        """
        if self.scheme != "fractional":
            return {}
        return {k: s.max_seconds() for k, s in self._frac.items()}

    def set_state(self, u=None, p=None) -> None:
        """Set the velocity (and, for the fractional scheme, the pressure) of the current level t^n.

        Args:
            u: a callable x → (gdim, n) values, or a Function on the collapsed velocity space.
            p: a callable x → (n,) values, or a Function on the collapsed pressure space (fractional
                scheme: p^n of the incremental correction; default the hydrostatic p^0).
        """
        for val, target in ((u, self.u_n), (p, None)):
            if val is None:
                continue
            f = target if target is not None else (self._p if self.scheme == "fractional" else None)
            if f is None:
                continue
            if isinstance(val, fem.Function):
                f.x.array[:] = val.x.array
            else:
                f.interpolate(val)
        self.u_nm1.x.array[:] = self.u_n.x.array
        if self.scheme == "fractional":
            self._ut.x.array[:] = self.u_n.x.array
            self._write_state()
        else:
            self.w.x.array[np.asarray(self._v_map).reshape(-1)] = self.u_n.x.array

    def set_grains(self, x: np.ndarray, radius: np.ndarray, v: np.ndarray | None = None,
                   omega: np.ndarray | None = None) -> None:
        """Place the grains (positions x [m], radii [m], velocities v [m/s], ω [1/s]) for the next solve.

        2D: x, v given as (N, 2) or (N, 3); ω as (N,) about z or (N, 3).
        """
        x = np.asarray(x, float)
        n = x.shape[0] if x.ndim == 2 else x.reshape(-1, self.gdim).shape[0]
        x3 = np.zeros((n, 3))
        x3[:, : min(x.reshape(n, -1).shape[1], 3)] = x.reshape(n, -1)[:, :3]
        v3 = np.zeros((n, 3))
        if v is not None:
            vv = np.asarray(v, float).reshape(n, -1)
            v3[:, : vv.shape[1]] = vv
        o3 = np.zeros((n, 3))
        if omega is not None:
            oo = np.asarray(omega, float)
            if self.gdim == 2 and oo.size == n:
                o3[:, 2] = oo.reshape(-1)
            else:
                o3[:] = oo.reshape(n, 3)
        if self.gdim == 2:
            if np.any(x3[:, 2] != 0) or np.any(v3[:, 2] != 0) or np.any(o3[:, :2] != 0):
                raise ValueError("2D mesh: grains must lie in z = 0, move in (x, y) and rotate about z")
        if self._placed and self.x_grains.shape[0] == n and self._steps not in self._I_hist:
            # ∫_{V_j} u at t^n with the α of t^n, before α moves to t^{n+1}
            _, _, Iu, Iru = self._grain_integrals()
            self._I_hist = {k: v for k, v in self._I_hist.items() if k >= self._steps - 1}
            self._I_hist[self._steps] = (Iu, Iru)
        elif self.x_grains.shape[0] != n:
            self._I_hist = {}
        self._placed = True
        self.indicator.update(x3, radius, v3, o3)
        ind = self.indicator
        self.alpha.x.array[:] = ind.alpha
        mom = (ind.alpha[:, None] * ind.velocity)[:, : self.gdim]
        self.momentum.x.array[:] = mom.reshape(-1)
        if self.forcing == "direct":
            # α2 = I₂(α_h), m2 = I₂(m_h): the penalty's P1 fields at the P2 nodes
            self._alpha2 = self._nodal.interpolate(ind.alpha)
            self._m2 = self._nodal.interpolate(mom)
        self.x_grains = x3.copy()
        self._v_grains = v3
        self._o_grains = o3
        self._coef = ind.alpha[ind.entries_point] * ind.entries_weight          # a_j(v) = c α_j
        owned = self._owned1[ind.entries_point]
        self._coef_owned = np.where(owned, self._coef, 0.0)
        vol = np.zeros(n)
        np.add.at(vol, ind.entries_grain, self._coef_owned * self._M[ind.entries_point])
        self._vol_alpha = self.comm.allreduce(vol, op=MPI.SUM)
        # j = (2/3) Σ a_j(v) (∫ φ_v r dV)·r_v, the α-weighted polar moment (trace(J)/3, ≈ ∫ α (2/3) r²)
        X3 = np.zeros((ind.entries_point.shape[0], 3))
        X3[:, : self.gdim] = self._X[ind.entries_point]
        centres = ind.points[ind.entries_point] - ind.entries_r
        mv = X3 - centres * self._M[ind.entries_point][:, None]
        jj = np.zeros(n)
        np.add.at(jj, ind.entries_grain, self._coef_owned * (2.0 / 3.0) * np.sum(mv * ind.entries_r, axis=1))
        self._j_alpha = self.comm.allreduce(jj, op=MPI.SUM)

    # -- solves ------------------------------------------------------------------------------------
    def solve_steady(self) -> None:
        """Steady penalised Stokes with the current grains (Brinkman penalty ρ/τ inside them)."""
        self._solver("steady").solve(self.w, reassemble_matrix=True)

    def _set_time_coefficients(self) -> None:
        """BDF (a0, a1, a2) and extrapolation (e0, e1) of the next step: BDF1 first (or bdf=1), else BDF2."""
        first = self._steps == 0 or self.bdf == 1
        self._bdf_used = 1 if first else 2
        if first:
            self._a0.value, self._a1.value, self._a2.value = 1.0, -1.0, 0.0
            self._e0.value, self._e1.value = 1.0, 0.0
        else:
            self._a0.value, self._a1.value, self._a2.value = 1.5, -2.0, 0.5
            self._e0.value, self._e1.value = 2.0, -1.0

    def step(self) -> None:
        """One fluid step t^n → t^{n+1} with the grains of the last `set_grains` (at t^{n+1})."""
        self._set_time_coefficients()
        if self.scheme == "fractional":
            self._step_fractional()
        else:
            self.iterations = {"step": self._solver("step").solve(self.w, reassemble_matrix=True)}
            self.u_nm1.x.array[:] = self.u_n.x.array
            self.u_n.x.array[:] = self.w.x.array[np.asarray(self._v_map).reshape(-1)]
        self._steps += 1

    # -- diagnostics --------------------------------------------------------------------------------
    def velocity(self) -> fem.Function:
        """U at the last solve (a collapsed P2 Function)."""
        return self.w.sub(0).collapse()

    def mean_velocity(self) -> np.ndarray:
        """(1/|Ω|) ∫ u dV, (gdim,)."""
        uh = self.w.sub(0)
        vol = self.comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=self.msh))), op=MPI.SUM)
        return np.array([self.comm.allreduce(fem.assemble_scalar(fem.form(uh[i] * ufl.dx)), op=MPI.SUM)
                         for i in range(self.gdim)]) / vol

    def forcing_total(self) -> np.ndarray:
        """∫ f dV [N] (per unit depth in 2D), the force of the immersed forcing on the fluid, (gdim,)."""
        if self.forcing == "direct":
            return self._nodal.integral(self._fd.x.array.reshape(-1, self.gdim), self.comm)
        uh = self.w.sub(0)
        f = self._lam * (self.momentum - self.alpha * uh)
        return np.array([self.comm.allreduce(fem.assemble_scalar(fem.form(f[i] * ufl.dx)), op=MPI.SUM)
                         for i in range(self.gdim)])

    def _grain_integrals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per grain: ∫ f_j, ∫ r × f_j, ∫_{V_j} u, ∫_{V_j} r × u (3D vectors; 2D: z-torques)."""
        gdim = self.gdim
        ind = self.indicator
        gv = self._vertex_vector(self._g_form, self.V1).reshape(-1, gdim)
        kv = self._vertex_vector(self._k_form, self.V1 if gdim == 3 else self.S1)
        kv = kv.reshape(-1, 3) if gdim == 3 else kv.reshape(-1, 1)
        if self.forcing == "direct" and self.rate_velocity == "solenoidal":
            # ∫_{V_j} u of the solenoidal u = ũ − Δt/(ρc₀)∇φ of the last step (c₀ of that step): in the BDF
            # difference of the rate term the φ^k then join p* (the standard form of the fractional step),
            # so F_j carries the pressure of the new level instead of (1/c₀) Δ∫_{V_j}∇φ
            sc = self.dt / (self.rho * self._phi_hist[0][1])
            gv = gv - sc * self._vertex_vector(self._gphi_form, self.V1).reshape(-1, gdim)
            kphi = self._vertex_vector(self._kphi_form, self.V1 if gdim == 3 else self.S1)
            kv = kv - sc * kphi.reshape(kv.shape)
        e_p = ind.entries_point
        e_g = ind.entries_grain
        a = self._coef_owned
        centres = self.points1()[e_p] - ind.entries_r               # image centre per entry
        g3 = np.zeros((e_p.shape[0], 3))
        g3[:, :gdim] = gv[e_p]
        X3 = np.zeros((e_p.shape[0], 3))
        X3[:, :gdim] = self._X[e_p]
        if gdim == 3:
            k3 = kv[e_p]
        else:
            k3 = np.zeros((e_p.shape[0], 3))
            k3[:, 2] = kv[e_p, 0]
        M = self._M[e_p]
        Vj = self._v_grains[e_g] + np.cross(self._o_grains[e_g], ind.entries_r)
        # ∫ φ_v (x − c) dV = X_v − c M_v ; ∫ φ_v (x − c) × u dV = k_v − c × g_v
        rm = X3 - centres * M[:, None]
        rxu = k3 - np.cross(centres, g3)
        lam = self.rho / self.tau
        n = self.x_grains.shape[0]
        out = [np.zeros((n, 3)) for _ in range(4)]
        if self.forcing == "direct":
            # f_j = I₂(a_j) s with s = f_h/α2 (0 where α2 = 0, where f_h = 0): Σ_j f_j = f_h, and ∫ f_j,
            # ∫ r × f_j are the vertex sums a_j(v) g'_v, a_j(v)(k'_v − c × g'_v) of s
            a2 = self._alpha2[:, None]
            s = np.divide(self._fd.x.array.reshape(-1, gdim), a2, out=np.zeros((a2.shape[0], gdim)),
                          where=a2 > 0)
            gs, ks = self._nodal.vertex_moments(s)
            gs3 = np.zeros((e_p.shape[0], 3))
            gs3[:, :gdim] = gs[e_p]
            if gdim == 3:
                ks3 = ks[e_p]
            else:
                ks3 = np.zeros((e_p.shape[0], 3))
                ks3[:, 2] = ks[e_p, 0]
            rxs = ks3 - np.cross(centres, gs3)
            np.add.at(out[0], e_g, a[:, None] * gs3)
            np.add.at(out[1], e_g, a[:, None] * rxs)
        else:
            np.add.at(out[0], e_g, a[:, None] * lam * (M[:, None] * Vj - g3))
            np.add.at(out[1], e_g, a[:, None] * lam * (np.cross(rm, Vj) - rxu))
        np.add.at(out[2], e_g, a[:, None] * g3)
        np.add.at(out[3], e_g, a[:, None] * rxu)
        return tuple(self.comm.allreduce(o, op=MPI.SUM) for o in out)

    def points1(self) -> np.ndarray:
        """Coordinates of the P1 nodes (owned + ghost), (n, 3)."""
        return self.indicator.points

    def hydrodynamic_forces(self, include_rate: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """F_j, T_j of (1.4)–(1.5) for every grain after the last solve, (N, 3) each [N, N m].

        2D: per unit depth, the torque along z. The rate ρ d/dt ∫_{V_j} u uses the BDF formula of the
        last step (∫_{V_j} u at earlier steps is recorded by `set_grains`); it is left out after a
        steady solve, before any step, or with ``include_rate=False``. Direct forcing: u is the solenoidal
        ũ − Δt/(ρc₀)∇φ of each level (``rate_velocity``, docs/ibm.md §3 "Grains at rest").
        """
        Ff, Tf, Iu, Iru = self._grain_integrals()
        g3 = np.zeros(3)
        g3[: self.gdim] = self.g
        F = -Ff - self.rho * self._vol_alpha[:, None] * g3[None, :]
        T = -Tf
        hist = self._I_hist
        n = self._steps
        if include_rate and n > 0 and (n - 1) in hist:
            if self._bdf_used == 2 and (n - 2) in hist:
                dI = 1.5 * Iu - 2.0 * hist[n - 1][0] + 0.5 * hist[n - 2][0]
                dJ = 1.5 * Iru - 2.0 * hist[n - 1][1] + 0.5 * hist[n - 2][1]
            else:
                dI, dJ = Iu - hist[n - 1][0], Iru - hist[n - 1][1]
            F += self.rho * dI / self.dt
            T += self.rho * dJ / self.dt
        return F, T

    def penalty_drag(self) -> dict[str, np.ndarray]:
        """The stiff, linear part of −∫ f_j dV and −∫ r × f_j dV, for an implicit update of the grains.

        −∫ f_j dV = β_j (u_j − v_j) + (explicit rest), β_j = ρ V_j^α / τ, u_j = ∫_{V_j} u dV / V_j^α;
        −∫ r × f_j dV ≈ γ_j (ω_j^f − ω_j) + (rest), γ_j = ρ j_j / τ, ω_j^f = ∫_{V_j} r × u dV / j_j,
        with j_j the α-weighted polar moment (trace/3 of the exact tensor). v_j, ω_j are those given to
        the last `set_grains`. Returns a dict with beta (N,), u (N, 3), gamma (N,), omega (N, 3),
        v_used, omega_used.
        """
        if self.forcing == "direct":
            raise ValueError("penalty_drag is defined for forcing = 'penalty' only (the direct forcing is "
                             "explicit in the grain velocity)")
        _, _, Iu, Iru = self._grain_integrals()
        V = np.maximum(self._vol_alpha, 1e-300)
        jj = np.maximum(self._j_alpha, 1e-300)
        lam = self.rho / self.tau
        return {"beta": lam * self._vol_alpha, "u": Iu / V[:, None], "gamma": lam * self._j_alpha,
                "omega": Iru / jj[:, None], "v_used": self._v_grains.copy(),
                "omega_used": self._o_grains.copy()}

    @property
    def solid_volumes(self) -> np.ndarray:
        """V_j^α = ∫ I_h(a_j) dV [m³] (2D: m²), per grain."""
        return self._vol_alpha

    def num_dofs(self) -> int:
        """Global number of (unreduced) Taylor–Hood dofs."""
        return self.W.dofmap.index_map.size_global * self.W.dofmap.bs

    # -- checkpoint and restart (vansfem.runs.checkpoint) -------------------------------------------
    _STATE_FRACTIONAL = ("_ut", "_p", "_p_star", "_phi", "_div")

    def state_dict(self) -> dict[str, np.ndarray | float | int]:
        """Everything the next `step` and `hydrodynamic_forces` read, as this rank's arrays (npz-storable).

        The dof values (owned and ghost) of (u, p) and the BDF history uⁿ, uⁿ⁻¹; the step count and
        the BDF order of the last step; the grains of the last `set_grains` (x, v, ω: the indicator α
        and the rigid momentum are rebuilt from them) and ∫_{V_j} u, ∫_{V_j} r × u of the earlier
        levels (the rate term of (1.4)–(1.5)). Fractional scheme: ũ, p, p*, φ, Π∇·ũ, the φ history
        of the incremental correction and each Krylov solver's last solution (its initial guess for
        the next solve, ``ksp_initial_guess_nonzero``); direct forcing: f_h (the next step's warm
        start) and the slip history.
        The preconditioners are not stored: the constant ones (GAMG of the P1 Laplacian, Jacobi) are
        rebuilt from the same matrix at the first solve, the velocity's from the matrix it reassembles
        every step anyway.
        """
        out: dict[str, np.ndarray | float | int] = {
            "w": self.w.x.array.copy(), "u_n": self.u_n.x.array.copy(), "u_nm1": self.u_nm1.x.array.copy(),
            "steps": int(self._steps), "bdf_used": int(self._bdf_used), "placed": int(self._placed),
            "x_grains": self.x_grains.copy()}
        if self._placed:
            out.update(v_grains=self._v_grains.copy(), o_grains=self._o_grains.copy())
        out["I_hist.levels"] = np.array(sorted(self._I_hist), dtype=np.int64)
        for k, (iu, iru) in self._I_hist.items():
            out[f"I_hist.{k}.u"], out[f"I_hist.{k}.ru"] = iu.copy(), iru.copy()
        if self.scheme == "fractional":
            for name in self._STATE_FRACTIONAL:
                out[f"frac.{name}"] = getattr(self, name).x.array.copy()
            for k, (phi_k, c0_k) in enumerate(self._phi_hist):
                out[f"frac.phi_hist.{k}"], out[f"frac.phi_hist.{k}.c0"] = phi_k.copy(), float(c0_k)
            for name, solver in self._frac.items():
                out[f"frac.xr.{name}"] = solver.xr.getArray().copy()
            if self.forcing == "direct":
                out.update({"direct.fd": self._fd.x.array.copy(),
                            "direct.slip": np.array(self.slip_history, dtype=float),
                            "direct.assemblies": int(self._velocity_assemblies)})
        return out

    def load_state_dict(self, d: dict, radius: np.ndarray | None = None) -> None:
        """Restore a :meth:`state_dict` of this rank (same mesh, partition and options).

        Args:
            d: the state.
            radius: the grains' radii [m] (the indicator is rebuilt from the saved grains with them);
                required when the state has grains.

        Raises:
            ValueError: a field whose local size differs (another mesh or partition), or no radius.
        """
        from vansfem.vans.io import restore_local_values

        def put(target: np.ndarray, value, name: str) -> None:
            restore_local_values(target, value, "IBM", "flow", name)

        for name, f in (("w", self.w), ("u_n", self.u_n), ("u_nm1", self.u_nm1)):
            put(f.x.array, d[name], name)
        if int(d["placed"]):
            if radius is None:
                raise ValueError("radius = None: the IBM checkpoint has grains, give their radii [m]")
            # the indicator from the saved grains (set_grains records no ∫u while nothing is placed)
            self._placed = False
            self.x_grains = np.zeros((0, 3))
            self.set_grains(np.asarray(d["x_grains"]), np.asarray(radius), np.asarray(d["v_grains"]),
                            np.asarray(d["o_grains"]))
        self._steps = int(d["steps"])
        self._bdf_used = int(d["bdf_used"])
        self._I_hist = {int(k): (np.array(d[f"I_hist.{k}.u"]), np.array(d[f"I_hist.{k}.ru"]))
                        for k in np.atleast_1d(d["I_hist.levels"])}
        if self.scheme == "fractional":
            for name in self._STATE_FRACTIONAL:
                put(getattr(self, name).x.array, d[f"frac.{name}"], name)
            self._phi_hist = [(np.array(d[f"frac.phi_hist.{k}"]), float(d[f"frac.phi_hist.{k}.c0"]))
                              for k in range(len(self._phi_hist))]
            for name, solver in self._frac.items():
                arr = solver.xr.getArray()
                put(arr, d[f"frac.xr.{name}"], f"xr.{name}")
            if self.forcing == "direct":
                put(self._fd.x.array, d["direct.fd"], "f_direct")
                self.slip_history = [float(s) for s in np.atleast_1d(d["direct.slip"])]
                self._velocity_assemblies = int(d["direct.assemblies"])
