"""The VANS/DEM time loop: one fluid step Δt_f, N_sub DEM sub-steps, forces exchanged both ways.

One call of :meth:`VANSDEMCoupling.step` advances t^n → t^{n+1} = t^n + Δt_f (steps 1–4 describe
the default ``exchange="semi-implicit"``; ``"implicit"`` differs in steps 1–4, see below):

1. **Particles** (N_sub DEM steps of Δt_p = Δt_f/N_sub) under the fluid of t^n: the drag
   β_i (ũ_i − v_i), implicit in v_i (docs/design.md §3), with ũ_i = ∫ K_i u^n dx the kernel average of the
   fluid velocity (the transpose of the projection, so that the drag the fluid loses is exactly what
   the particles gain); in model A the pressure force −V_i (∇p)~_i, in model B the buoyancy
   −ρ_f V_i g and the drag coefficient β_i/ε_i (docs/design.md §4). The DEM returns the drag impulse
   J_i = Σ_k Δt_p β_i (ũ_i − v_i^{k+1}) it applied, which defines the sub-cycle mean velocity v̄_i.
2. **Projection** of the particles at t^{n+1}: φ^{n+1} (so ε^{n+1} = 1 − φ^{n+1} and the BDF
   ∂ε/∂t follow the particle motion over the step, and the fluid volume is conserved), the drag
   coefficient field B = Σ β_i K_i and B_v = Σ β_i v̄_i K_i.
3. **Fluid** step to u^{n+1}, p^{n+1} with the drag B(⟨v⟩ − u^{n+1}) implicit in u (⟨v⟩ = B_v/B).

Exchange ledger (momentum balance to round-off). Over the step the fluid loses to the drag
Δt_f Σ_i β_i (ũ_i^{n+1} − v̄_i) while the particles received J_i = Δt_f β_i (ũ_i^n − v̄_i): the particles
used the fluid of t^n, the fluid the fluid of t^{n+1}. The difference c_i = β_i (ũ_i^{n+1} − ũ_i^n) is
owed to the particles and given to them as an explicit force during the next sub-cycle (a deferred
correction: the drag is implicit on both sides, yet conservative). The ledger sums both sides from
independent discrete quantities (FE integrals for the fluid, DEM impulses for the particles) and checks
fluid loss = particle gain + pending correction to round-off.

The pressure force of model A is lagged: the grains feel −V_i (∇p^n)~_i over the sub-cycle while the
fluid equation holds −ε∇p^{n+1}. The split is consistent (Σ_i V_i (∇p)~_i = ∫ φ ∇p dx for any p), but
the lag leaves an O(Δt_f) mismatch, which the ledger reports (``pressure_lag``) rather than corrects: a
deferred correction of the pressure part feeds the incompressibility constraint back explicitly and is
unstable (measured: the kinetic energy of a small collapse grew to 38 E_p⁰ with it); lagged, the
coupling is stable. Model B has no pressure exchange (buoyancy −ρ_f V_i g).

``exchange="implicit"`` makes the drag implicit for both phases within the step, so that
the step is no longer bounded by the grains' relaxation time τ_i = m_i/β_i. The sub-cycle runs as above
under ũ^n and returns J_i^*; with the contact and pressure forces of the sub-cycle held, the grain's final
velocity and its drag impulse are affine in the fluid velocity it sees, with the exact sensitivity of the
DEM's 2 N_sub implicit half kicks (h = Δt_p/2, a_i = hβ_i/m_i; dem/integrate.py)

    ∂J_i/∂ũ_i = γ_i = m_i s_i,    s_i = 1 − (1 + a_i)^(−2 N_sub)    [kg],

(γ_i → Δt_f β_i for Δt_f ≪ τ_i, → m_i for Δt_f ≫ τ_i). The fluid step then solves with the grains'
response folded in: the drag the fluid loses is J_i^* + γ_i (ũ_i^{n+1} − ũ_i^n)
= Δt_f (γ_i/Δt_f)(ũ_i^{n+1} − w_i), w_i = ũ_i^n − J_i^*/γ_i, i.e. the β-implicit fluid solve with the
coefficient B = Σ_i K_i γ_i/Δt_f and
⟨v⟩ = Σ_i K_i γ_i w_i / B. After the solve each grain gets the velocity correction s_i (ũ_i^{n+1} − ũ_i^n)
(the momentum γ_i Δũ_i): the grain update is consistent with the fluid solve, nothing is owed between
steps, and the ledger (fluid loss = grain gain) is exact. At Δt_f ≫ τ_i the fluid sees the grains' inertia
m_i/Δt_f instead of a drag stiffer than the step (the mixture limit). The positions keep the sub-cycle's
drift (the correction moves them from the next step on: first order in Δt_f). In the sub-cycle the grains
relax towards u* = ũ^n − c_i (v − v̄_i^{n−1}), c_i = φ_i/ε_i: the answer of a fluid slaved by continuity
(u = −φv/ε in a dense bed) to the grain's own velocity change, which is the plain drag at a fixed point;
without it the slaved uniform mode grows by φ/ε per step. s_i and γ_i are then those of the sub-cycle's
coefficient β_i(1 + c_i), times 1/(1 + c_i).

Model A: the grains feel −V_i(∇p^n)~ over the sub-cycle, and a grain hands the share
κ_i = 1 − m_i s'_i/(β'_i Δt_f) of a held force to the fluid through its drag (s'_i the sensitivity of the
coefficient β'_i = β_i(1 + c_i)). Lagged, that share makes the slaved uniform mode grow by κφ/ε per step
beyond Δt_f ≈ τ_p. For the grains with Δt_f β_i/m_i ≥ 0.3 (0.25 from φ_i = 0.57), θ_i = 1, it is taken
implicitly: the fluid holds −(ε + φ_κ)∇p^{n+1} + φ_κ∇p^n, φ_κ = Σ_i K_i κ_i V_i (`VANSSolver.pressure_weight`
and the explicit force), and the grain gets (s'_i/β'_i) ΔF_i, ΔF_i = −V_i Δ(∇p)~_i, after the solve. Those
grains use the predictor c_i = clip(1 + 3/(Δt_f β_i/m_i), 2.5, 8) φ_i/ε_i. Thresholds and factor come from
the stability map of the slaved uniform mode (docs/coupling.md, "The implicit exchange").

**On the distributed DEM** (``sim`` a `dem.parallel.DistributedSimulation`) every per-grain array of
the coupling holds this rank's owned grains, in the DEM's owned order; the arrays that span a sub-cycle
(ũ_i, (∇p)~_i, the debt c_i, β_i, v̄_i, and the implicit exchange's predictor) travel with their grains
through the DEM's migrations (`DistributedSimulation.carry`); the projection routes the grains to the mesh
ranks their kernels reach (`Projector(distributed=True)`); the ledger's grain sums are reduced over the
ranks. docs/coupling.md, "On the distributed DEM".

``exchange="explicit"`` instead gives the fluid the grains' own drag Σ_i K_i β_i (v̄_i − ũ_i^n),
with the fluid velocity of t^n (no implicit drag in u): the drag needs no pending term, but the scheme
is only stable while Δt_f B/(ρ_f ε) is below about one (St → 0 needs an implicit exchange).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import dolfinx_solver  # noqa: F401  (must precede dolfinx / petsc4py)
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from dem.parallel import DistributedSimulation
from dem.simulation import Simulation, SimulationUnstable
from vansfem.coupling.exchange import gather_by_id, scatter_by_id
from vansfem.coupling.projection import Projector
from vansfem.coupling.stability import EXCHANGES, STABILITY_FACTOR, exchange_sensitivity
from vansfem.vans.closures import ClosureRangeWarning, DragLaw, reynolds_particle
from vansfem.vans.solver import VANSSolver

__all__ = ["CouplingStabilityWarning", "CouplingUnstable", "ExchangeLedger", "VANSDEMCoupling"]

REBALANCE_EVERY = 20
"""Distributed DEM: fluid steps between two checks of the grain balance of the slabs."""
REBALANCE_IMBALANCE = 1.1
"""Distributed DEM: new balanced slabs when the most loaded rank owns more than this × N/P grains."""

PHI_PACKING_LIMIT = 0.74
"""Densest packing of equal spheres (Kepler): a projected φ above it means the run has gone wrong."""


class _OwnedGrains:
    """This rank's owned grains of a distributed DEM, as the coupling reads a ParticleState (copies)."""

    def __init__(self, sim: DistributedSimulation) -> None:
        self.ids = sim.global_ids
        self.x = sim.owned("x")
        self.v = sim.owned("v")
        self.radius = sim.owned("radius")
        self.mass = sim.owned("mass")
        self.volume = 4.0 / 3.0 * np.pi * self.radius**3


class CouplingStabilityWarning(UserWarning):
    """The fluid step exceeds the measured stability bound of the coupling."""


class CouplingUnstable(RuntimeError):
    """The coupled run left the physical range (NaN, φ above packing, DEM instability)."""


@dataclass
class ExchangeLedger:
    """Cumulative momentum exchanged between fluid and particles [N s] (per the 3D slab in 2D).

    Attributes:
        fluid_loss: Σ over steps of the momentum the fluid gave to the particles (FE integrals).
        particle_gain: Σ over steps of the momentum the particles received (DEM impulses).
        pending: the correction owed to the particles, applied during the next sub-cycle.
        pressure_fluid: Σ Δt_f ∫ −φ ∇p^{n+1} dx: the pressure share the fluid equation gives up (model A).
        pressure_particles: Σ Δt_f Σ_i −V_i (∇p^n)~_i: what the grains received (lagged by one step).
    """

    fluid_loss: np.ndarray = field(default_factory=lambda: np.zeros(3))
    particle_gain: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pending: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pressure_fluid: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pressure_particles: np.ndarray = field(default_factory=lambda: np.zeros(3))
    resolved: int = 3

    @property
    def residual(self) -> np.ndarray:
        """fluid_loss − particle_gain − pending on the resolved axes: zero to round-off.

        In the 2D spanwise-averaged mode only x and y are resolved: the averaged fluid has no spanwise
        velocity, and the spanwise drag on the grains goes to the unresolved spanwise flow.
        """
        r = self.fluid_loss - self.particle_gain - self.pending
        return r[: self.resolved]

    @property
    def scale(self) -> float:
        """A magnitude to judge the residual against (max of the absolute sums)."""
        k = self.resolved
        return float(max(np.abs(self.fluid_loss[:k]).max(), np.abs(self.particle_gain[:k]).max(), 1e-300))

    @property
    def pressure_lag(self) -> np.ndarray:
        """pressure_fluid − pressure_particles on the resolved axes: the O(Δt_f) lag of model A."""
        return (self.pressure_fluid - self.pressure_particles)[: self.resolved]


class VANSDEMCoupling:
    """Advance a DEM simulation and a VANS solver together (see the module docstring).

    Args:
        sim: the DEM (gravity set in it; the fluid forces come in through ``set_external``).
        solver: the VANS solver; its particle fields must live in the projector's space.
        projector: particles → mesh (its space DG0 is what makes the ledger exact).
        drag: the drag closure β(φ) (3.1).
        rho_f: fluid density ρ_f [kg/m³].
        eta: fluid viscosity η [Pa s].
        n_sub: DEM sub-steps per fluid step, ≥ 1.
        reynolds_correction: multiply β_i by (1 + Re_p/60) of (3.1) with the particle's own slip.
        deps_dt: keep ∂ε/∂t (and the ε history of ∂(εu)/∂t); False freezes ε within each step, which
            violates the fluid volume balance by ∫∂ε/∂t dx (measured by the mass residual).
        exchange: "semi-implicit" (default: implicit drag in u, the grains under ũ^n, deferred correction;
            stable for Δt_f ≤ 0.25 τ_p), "implicit" (the grains' response folded into the fluid solve, see
            the module docstring) or "explicit".
        phi_max: stop when the projected φ exceeds it (default: densest packing 0.74).

    Raises:
        ValueError: inconsistent arguments, before any step.
    """

    def __init__(self, sim: Simulation, solver: VANSSolver, projector: Projector, drag: DragLaw,
                 *, rho_f: float, eta: float, n_sub: int, reynolds_correction: bool = False,
                 deps_dt: bool = True, exchange: str = "semi-implicit", repayment: float = 0.2,
                 phi_max: float = PHI_PACKING_LIMIT) -> None:
        if not (isinstance(n_sub, int | np.integer) and n_sub >= 1):
            raise ValueError(f"n_sub = {n_sub!r}: allowed an integer >= 1")
        if exchange not in EXCHANGES:
            raise ValueError(f"exchange = {exchange!r}: allowed one of {EXCHANGES}")
        if not (rho_f > 0 and eta > 0):
            raise ValueError(f"rho_f = {rho_f}, eta = {eta}: both must be > 0")
        if not 0 < repayment <= 1:
            raise ValueError(f"repayment = {repayment}: allowed (0, 1]")
        if not 0 < phi_max <= 1:
            raise ValueError(f"phi_max = {phi_max}: allowed (0, 1]")
        if projector.mesh is not solver.mesh:
            raise ValueError("the projector and the solver must share one mesh")
        if solver.E.element.signature != projector.V.element.signature:
            raise ValueError("the solver's particle fields (particle_element) must be in the "
                             f"projector's space {projector.space}")
        self.sim, self.solver, self.projector, self.drag = sim, solver, projector, drag
        self.rho_f, self.eta = float(rho_f), float(eta)
        self.n_sub = int(n_sub)
        self.reynolds_correction = reynolds_correction
        self.deps_dt = deps_dt
        self.exchange = exchange
        self.phi_max = phi_max
        self.repayment = float(repayment)
        self._warned = False
        self._warned_re = False
        self.model = solver.model
        self.gdim = solver.mesh.geometry.dim
        self.depth = projector.spanwise_depth if projector.spanwise_depth is not None else 1.0
        self.ledger = ExchangeLedger(resolved=self.gdim)
        self.timings: dict[str, float] = dict.fromkeys(
            ("dem", "projection", "fluid_assembly", "fluid_solve", "interpolation", "other"), 0.0)
        # CPU (process) seconds of the DEM's kernels: the serial DEM's whole sub-cycle, the distributed
        # DEM's kernels without its messages (a measure the waits of a loaded machine do not inflate)
        self.timings["dem_compute_cpu"] = 0.0
        if isinstance(sim, DistributedSimulation):
            # of "dem": the distributed DEM's communication (rebuilds with migration, ghost updates, the
            # reductions; their waits include the other rank's imbalance), from its own timers
            self.timings.update(dict.fromkeys(("dem_rebuild", "dem_ghost_update", "dem_allreduce"), 0.0))
        self.n_steps = 0
        self.n_rebalances = 0
        g = np.asarray(sim.gravity, dtype=float)
        self._g = g
        self.distributed = isinstance(sim, DistributedSimulation)
        if self.distributed != projector.distributed:
            raise ValueError(f"a {type(sim).__name__} needs a Projector with distributed = "
                             f"{self.distributed}")
        self._comm = sim.comm if self.distributed else None
        self._d_ref = None
        if self.distributed:
            if sim.comm.Get_size() != solver.comm.Get_size() or sim.comm.Get_rank() != solver.comm.Get_rank():
                raise ValueError("the distributed DEM and the mesh must use the same ranks")
            # the mean diameter of all grains (the drag law's d), fixed: the radii do not change
            r = sim.owned("radius")
            tot = self._comm.allreduce(np.array([2.0 * float(r.sum()), float(r.size)]), op=MPI.SUM)
            self._d_ref = float(tot[0] / tot[1])
        n = sim.n_owned if self.distributed else sim.n_particles
        self._u_tilde = np.zeros((n, 3))      # ũ_i of the fluid the next sub-cycle uses
        self._gp_tilde = np.zeros((n, 3))     # (∇p)~_i likewise
        self._debt = np.zeros((n, 3))         # momentum owed to each particle [N s]
        self._beta_i = np.zeros(n)
        self._v_ref = np.zeros((n, 3))        # v̄_i of the last sub-cycle: the grain flux ũ^n answers to
        self._last_exchange = None            # (J_i, held force, velocity correction, Δt_f) of the last step
        # FE integrals of the fluid side of the ledger (per unit depth in 2D, hence × depth)
        msh = solver.mesh
        self._e = [fem.Constant(msh, np.eye(self.gdim)[k]) for k in range(self.gdim)]
        beta_t = solver.coefficients.beta if self.model == "A" else solver.coefficients.beta / solver.eps
        self._drag_forms = [fem.form(ufl.inner(beta_t * (solver.u - solver.vp), e) * ufl.dx)
                            for e in self._e]
        self._pressure_forms = [fem.form(-(1.0 - solver.eps) * ufl.inner(ufl.grad(solver.p), e)
                                         * ufl.dx) for e in self._e]
        Vg = fem.functionspace(msh, ("DG", 0, (self.gdim,)))
        self._grad_p = fem.Function(Vg, name="grad_p")   # ∇p of P1 p is exact in DG0
        self._grad_p_expr = fem.Expression(ufl.grad(solver.p), Vg.element.interpolation_points)
        self._force_forms = [fem.form(ufl.inner(solver.force, e) * ufl.dx) for e in self._e]
        self._kappa_forms = [fem.form(ufl.inner(solver.pressure_weight * ufl.grad(solver.p), e) * ufl.dx)
                             for e in self._e]
        self._explicit = exchange == "explicit"
        self._implicit = exchange == "implicit"
        self._continuity_response = 1.0       # c_i = φ_i/ε_i of the implicit exchange's predictor
        self._implicit_pressure = True          # model A: the pressure share of the implicit exchange
        self._c_floor = 2.5
        # the DG0 vector fields are stored block by block in the scalar dof order (checked, since the
        # exchange relies on it to write B_v/B into ⟨v⟩_p)
        if projector.space != "DG0":
            raise ValueError("the coupling needs the projector's DG0 space (exact exchange ledger)")
        probe = np.arange(projector.vp.x.array.size, dtype=float)
        projector.vp.x.array[:] = probe
        if not np.array_equal(projector.rows(projector.vp), probe.reshape(-1, self.gdim)):
            raise ValueError("the projector's DG0 vector dofs are not stored in scalar-dof order")
        projector.vp.x.array[:] = 0.0

    # -- helpers ------------------------------------------------------------------------------------
    def _grains(self):
        """The grains the coupling acts on: the serial DEM's state, or this rank's owned grains (a copy)."""
        return _OwnedGrains(self.sim) if self.distributed else self.sim.state

    def _gsum(self, a: np.ndarray) -> np.ndarray:
        """Σ_i a_i over all grains (every rank's owned grains in the distributed DEM)."""
        s = a.sum(axis=0)
        return self._comm.allreduce(s, op=MPI.SUM) if self.distributed else s

    def _set_velocity(self, st, v: np.ndarray) -> None:
        if self.distributed:
            self.sim.set_owned_velocity(v)
        else:
            st.v[:] = v

    def _carry(self, arrays: dict[str, np.ndarray]) -> None:
        if self.distributed:
            self.sim.carry(arrays)

    def _carried(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The arrays of `_carry` after a DEM sub-cycle, in the grains' order then (migrated with them)."""
        return self.sim.carried() if self.distributed else arrays

    def _integral(self, forms: list) -> np.ndarray:
        out = np.zeros(3)
        for k, f in enumerate(forms):
            out[k] = self.solver.comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM)
        return out * self.depth

    def _pad(self, a: np.ndarray) -> np.ndarray:
        if a.shape[1] == 3:
            return a
        out = np.zeros((a.shape[0], 3))
        out[:, : a.shape[1]] = a
        return out

    def _particle_coefficients(self, phi_i: np.ndarray, slip: np.ndarray | None) -> np.ndarray:
        """β_i [kg/s] with F_i = β_i (u − v_i): the drag law per grain, β_i = V_i β(φ_i)/φ_i.

        Laws with their own Re_p dependence (`DragLaw.needs_slip`: Di Felice, Beetstra, Gidaspow) get the
        grain's slip |ũ_i − v_i| when it is known (not at the initialisation, where the grains rest).
        """
        state = self._grains()
        d_i = 2.0 * state.radius
        d_ref = float(d_i.mean()) if self._d_ref is None else self._d_ref
        phi_c = np.clip(phi_i, 1e-12, None)
        # (3.1) is written for one diameter d; at φ → 0 it is Stokes' 3πηd, so each grain uses its own
        # d_i: V_i β(φ)/φ ∝ d_i³/d² → scale by (d_ref/d_i)².
        if self.drag.needs_slip and slip is not None:
            b = self.drag(phi_c, self.eta, d_ref, rho_f=self.rho_f, slip=np.linalg.norm(slip, axis=1))
        else:
            b = self.drag(phi_c, self.eta, d_ref)
        beta = b / phi_c * state.volume * (d_ref / d_i) ** 2
        if self.reynolds_correction and slip is not None and self.drag.kind == "lacaze":
            re_p = reynolds_particle(phi_i, np.linalg.norm(slip, axis=1), d_ref, self.rho_f, self.eta)
            if not self._warned_re and float(re_p.max()) > 1.0:
                self._warned_re = True
                warnings.warn(f"Re_p = {float(re_p.max()):.3g} > 1: outside the range of (3.1)'s linear "
                              "correction (seed §3.1)", ClosureRangeWarning, stacklevel=3)
            beta = beta * (1.0 + re_p / 60.0)
        if self.model == "B":
            beta = beta / (1.0 - phi_i)
        return beta

    def _phi_at_particles(self) -> np.ndarray:
        """φ_i: the kernel average of the last projected φ at each grain [-]."""
        return self.projector.kernel_average(self.projector.rows(self.projector.phi))[:, 0]

    def _fluid_at_particles(self) -> tuple[np.ndarray, np.ndarray]:
        """(ũ_i, (∇p)~_i) of the current fluid, as kernel averages (transpose of the projection)."""
        t0 = time.perf_counter()
        u_t = self._pad(self.projector.kernel_average(self.solver.u))
        self._grad_p.interpolate(self._grad_p_expr)
        gp_t = self._pad(self.projector.kernel_average(self._grad_p))
        self.timings["interpolation"] += time.perf_counter() - t0
        return u_t, gp_t

    def _project(self, v_mean: np.ndarray, beta_i: np.ndarray):
        t0 = time.perf_counter()
        st = self._grains()
        fields = self.projector.project(st.x, st.radius, v=v_mean, drag_coefficient=beta_i, **self._ids(st))
        self.timings["projection"] += time.perf_counter() - t0
        rep = fields.report
        if not np.isfinite(rep.phi_peak) or rep.phi_peak > self.phi_max:
            raise CouplingUnstable(
                f"projected solid fraction {rep.phi_peak:.4f} at {np.round(rep.phi_peak_location, 6)} "
                f"exceeds phi_max = {self.phi_max} (the densest packing): stopping")
        return fields

    def _ids(self, st) -> dict[str, np.ndarray]:
        return {"ids": st.ids} if self.distributed else {}

    def _set_fluid_fields(self, fields) -> None:
        s = self.solver
        phi = fields.phi.x.array
        s.eps.x.array[:] = 1.0 - phi
        B = fields.beta.x.array
        Bv = fields.beta_v.x.array.reshape(-1, self.gdim)
        vp = np.zeros_like(Bv)
        np.divide(Bv, B[:, None], out=vp, where=B[:, None] > 0)
        # model B: the solver divides β by ε; the projected B already holds β_i/ε_i
        s.beta.x.array[:] = B if self.model == "A" else B * s.eps.x.array
        s.vp.x.array[:] = vp.ravel()
        if not self.deps_dt:
            s.eps_n.x.array[:] = s.eps.x.array
            s.eps_nm1.x.array[:] = s.eps.x.array
        s.fields_updated(eps=True, beta=True, vp=True, force=False)

    # -- the time loop ------------------------------------------------------------------------------
    def initialise(self, steady: bool = True) -> None:
        """Project the particles at rest, set ε⁰, and (steady=True) solve for the fluid at rest.

        With the particles at rest the steady solution is hydrostatic: the grains then start under
        their buoyant weight rather than their full weight.
        """
        st = self._grains()
        zero = np.zeros_like(st.v)
        fields = self._project(zero, np.ones(st.v.shape[0]))
        phi_i = self._phi_at_particles()
        self._beta_i = self._particle_coefficients(phi_i, None)
        fields = self._project(st.v, self._beta_i)
        self._set_fluid_fields(fields)
        self.solver.initialise(eps=self.solver.eps, t=self.sim.time)
        if steady:
            info = self.solver.solve_steady()
            self.timings["fluid_assembly"] += info.assemble_time
            self.timings["fluid_solve"] += info.solve_time
            self.solver.initialise(u=self.solver.u, eps=self.solver.eps, p=self.solver.p,
                                   t=self.sim.time)
        self._u_tilde, self._gp_tilde = self._fluid_at_particles()
        self._v_ref = st.v.copy()

    def hydro_force(self) -> np.ndarray:
        """F_i [N]: the hydrodynamic force the coupling applied to each grain, averaged over the last step.

        F_i = (J_i + Δt_f F_i^held + m_i Δv_i)/Δt_f over the step t^n → t^{n+1}: J_i the drag impulse of the
        DEM sub-cycle (β_i (ũ_i − v_i), implicit in v_i), F_i^held the force held over the sub-cycle (model
        A: the lagged pressure force −V_i (∇p^n)~_i, buoyancy included; model B: the buoyancy −ρ_f V_i g;
        both plus the repayment of the deferred drag correction), m_i Δv_i the implicit exchange's velocity
        correction after the fluid solve (none for the semi-implicit and explicit exchanges). Gravity and
        contacts are not in it. Before the first step: the force of the current fluid, β_i (ũ_i − v_i)
        − V_i (∇p)~_i (model A) or − ρ_f V_i g (model B). Rows: the grains of `_grains` (this rank's owned
        grains on the distributed DEM, in the order of their ``ids``), (N, 3).
        """
        if self._last_exchange is None:
            st = self._grains()
            return self._beta_i[:, None] * (self._u_tilde - st.v) + self._pressure_force()
        impulse, held, correction, dt_fluid = self._last_exchange
        total = impulse + dt_fluid * held
        if correction is not None:
            total = total + correction
        return total / dt_fluid

    def _pressure_force(self) -> np.ndarray:
        """−V_i (∇p^n)~_i (model A) or the buoyancy −ρ_f V_i g (model B) [N]."""
        st = self._grains()
        if self.model == "A":
            return -st.volume[:, None] * self._gp_tilde
        return -self.rho_f * st.volume[:, None] * self._g[None, :]

    def step(self, dt_fluid: float, n_sub: int | None = None) -> dict[str, Any]:
        """Advance the fluid and the particles by Δt_f [s]; return a summary of the step.

        Args:
            dt_fluid: the fluid step Δt_f [s]; it may change from step to step (the solver's BDF2 uses the
                variable-step coefficients), e.g. from a :class:`vansfem.vans.timestep.CFLController`.
            n_sub: DEM sub-steps for this step (default: the constructor's); with a variable Δt_f pass
                ⌈Δt_f/Δt_p,max⌉ so that the DEM step stays at its stable size.
        """
        if not (dt_fluid > 0 and math.isfinite(dt_fluid)):
            raise ValueError(f"dt_fluid = {dt_fluid}: allowed a finite value > 0 [s]")
        if n_sub is None:
            n_sub = self.n_sub
        elif not (isinstance(n_sub, int | np.integer) and n_sub >= 1):
            raise ValueError(f"n_sub = {n_sub!r}: allowed an integer >= 1")
        sim = self.sim
        dt_p = dt_fluid / n_sub
        if abs(sim.dt - dt_p) > 1e-12 * dt_p:
            sim.dt = dt_p
        # 1. the DEM sub-cycle under the fluid of t^n
        st = self._grains()
        phi_i = self._phi_at_particles()
        slip = self._u_tilde - st.v
        beta_i = self._particle_coefficients(phi_i, slip)
        if not self._warned and not self._implicit:
            tau_min = float(np.min(st.mass / np.maximum(beta_i, 1e-300), initial=np.inf))
            if self.distributed:
                tau_min = self._comm.allreduce(tau_min, op=MPI.MIN)
            if dt_fluid > STABILITY_FACTOR * tau_min:
                self._warned = True
                warnings.warn(f"dt_fluid = {dt_fluid:.4g} s exceeds the coupling's stability bound "
                              f"{STABILITY_FACTOR} min tau_p = {STABILITY_FACTOR * tau_min:.4g} s: expect "
                              "oscillations; reduce the fluid step", CouplingStabilityWarning, stacklevel=2)
        pressure_force = self._pressure_force()
        payment = self.repayment * self._debt                # paid over this sub-cycle [N s]
        self._debt -= payment
        force = pressure_force + payment / dt_fluid
        # the grain sums of what spans the sub-cycle are taken now; the per-grain arrays travel with
        # their grains through the DEM's migrations (distributed DEM) and are read back after it
        pressure_sum = self._gsum(pressure_force)
        payment_sum = self._gsum(payment)
        t0 = time.perf_counter()
        if self._implicit:
            # continuity predictor: the slaved fluid's answer to the grain's own velocity change,
            # u* = ũ^n − c_i (v − v̄^{n−1}), c_i = φ_i/ε_i (u = −φv/ε in a dense bed); β(u* − v) is
            # β(1 + c)(u_sub − v), and it is the plain drag β(ũ − v) at a fixed point
            # model A: grains whose relaxation time is short against the step (ratio Δt_f β_i/m_i above 0.3,
            # or 0.25 from φ_i = 0.57) take their pressure share implicitly (θ_i = 1, `_implicit_exchange`)
            # with the predictor c_i = clip(1 + 3/ratio, 2.5, 8) φ_i/ε_i; the others keep it lagged with
            # c_i = φ_i/ε_i. Thresholds and factor: the stability map of the slaved uniform mode
            # (docs/coupling.md, "The implicit exchange")
            ratio = dt_fluid * beta_i / st.mass
            if self.model == "A" and self._implicit_pressure:
                theta = ratio >= np.where(phi_i >= 0.57, 0.25, 0.3)
            else:
                theta = np.zeros(beta_i.shape, dtype=bool)
            factor = np.where(theta, np.clip(1.0 + 3.0 / np.maximum(ratio, 1e-300), self._c_floor, 8.0), 1.0)
            c_i = self._continuity_response * factor * phi_i / np.clip(1.0 - phi_i, 1e-3, None)
            self._theta = theta
            beta_sub = beta_i * (1.0 + c_i)
            u_sub = (self._u_tilde + c_i[:, None] * self._v_ref) / (1.0 + c_i[:, None])
            self._c_i, self._u_sub = c_i, u_sub
            sim.set_external(force=force, drag_coefficient=beta_sub, drag_velocity=u_sub)
        else:
            sim.set_external(force=force, drag_coefficient=beta_i, drag_velocity=self._u_tilde)
        span = {"beta_i": beta_i, "u_tilde": self._u_tilde, "gp_tilde": self._gp_tilde, "debt": self._debt,
                "v_ref": self._v_ref, "held_force": force}
        if self._implicit:
            span.update(c_i=self._c_i, u_sub=self._u_sub, theta=self._theta)
        self._carry(span)
        timers = dict(sim.timers) if self.distributed else None
        c0 = time.process_time()
        try:
            sim.step(n_sub)
        except SimulationUnstable as err:
            raise CouplingUnstable(f"DEM sub-cycle at t = {sim.time:.6g} s: {err}") from err
        if self.distributed and self.n_steps % REBALANCE_EVERY == REBALANCE_EVERY - 1:
            self._rebalance()
        self.timings["dem"] += time.perf_counter() - t0
        if timers is not None:
            for k in ("rebuild", "ghost_update", "allreduce"):
                self.timings["dem_" + k] += sim.timers[k] - timers[k]
            self.timings["dem_compute_cpu"] += sim.timers["compute_cpu"] - timers["compute_cpu"]
        else:
            self.timings["dem_compute_cpu"] += time.process_time() - c0
        span = self._carried(span)
        beta_i = span["beta_i"]
        self._u_tilde, self._gp_tilde = span["u_tilde"], span["gp_tilde"]
        self._debt, self._v_ref = span["debt"], span["v_ref"]
        if self._implicit:
            self._c_i, self._u_sub, self._theta = span["c_i"], span["u_sub"], span["theta"]
        st = self._grains()
        impulse = sim.drag_impulse()                         # J_i [N s]
        self._last_exchange = (impulse, span["held_force"], None, dt_fluid)   # `hydro_force`
        if self._implicit:
            return self._implicit_exchange(dt_fluid, n_sub, beta_i, impulse, pressure_sum)
        gained = self._gsum(impulse) + payment_sum
        v_mean = np.where(beta_i[:, None] > 0,
                          self._u_tilde - impulse / (np.maximum(beta_i, 1e-300)[:, None] * dt_fluid),
                          st.v)
        # 2. the particles at t^{n+1} on the mesh
        # explicit exchange: project the relative velocity, so that B_v = Σ_i K_i β_i (v̄_i − ũ_i^n) is
        # exactly minus the drag impulse rate the grains received, spread with the new kernel
        fields = self._project(v_mean - self._u_tilde if self._explicit else v_mean, beta_i)
        self._set_fluid_fields(fields)
        if self._explicit:
            self._explicit_force(fields)
        # 3. the fluid step
        info, u_new, gp_new = self._fluid_step(dt_fluid)
        # 4. the ledger and the correction owed to the particles
        t0 = time.perf_counter()
        loss = dt_fluid * (self._integral(self._drag_forms) - self._integral(self._force_forms))
        if not self._explicit:
            self._debt += dt_fluid * beta_i[:, None] * (u_new - self._u_tilde)
        return self._close_step(dt_fluid, loss, gained, pressure_sum, u_new, gp_new, beta_i, info, fields, t0)

    def _implicit_exchange(self, dt_fluid: float, n_sub: int, beta_i: np.ndarray, impulse: np.ndarray,
                           pressure_sum: np.ndarray) -> dict[str, Any]:
        """Steps 2–4 of ``exchange="implicit"`` (module docstring): the grains' response in the fluid.

        ``pressure_sum``: Σ_i of the pressure force the grains felt over the sub-cycle [N].
        """
        solver = self.solver
        st = self._grains()
        # s_i and γ_i = m_i s_i: the exact sensitivity of the sub-cycle's velocity and drag impulse to ũ_i
        c_i = self._c_i
        s_i = exchange_sensitivity(beta_i * (1.0 + c_i), st.mass, dt_fluid / n_sub, n_sub) / (1.0 + c_i)
        gamma = st.mass * s_i
        ok = gamma > 0
        gamma_c = np.where(ok, gamma, 1.0)
        w = np.where(ok[:, None], self._u_tilde - impulse / gamma_c[:, None], st.v)
        # the sub-cycle mean velocity v̄_i, from the drag impulse it applied (β'_i (u_sub − v̄_i) Δt_f = J_i)
        b_sub = beta_i * (1.0 + c_i)
        self._v_ref = np.where((b_sub > 0)[:, None],
                               self._u_sub - impulse / (np.maximum(b_sub, 1e-300)[:, None] * dt_fluid), st.v)
        # 2. the grains at t^{n+1} on the mesh: B = Σ K_i γ_i/Δt_f, B_v = Σ K_i (γ_i/Δt_f) w_i
        theta = self._theta
        pressure = bool(theta.any())
        if self.distributed:
            pressure = bool(self._comm.allreduce(pressure, op=MPI.LOR))
        if pressure:
            # model A, θ_i = 1: the share κ_i = 1 − m_i s'_i/(β'_i Δt_f) of a held force that the grain's
            # drag hands to the fluid within the step (∂J_i/∂F_i = −κ_i Δt_f), taken implicitly in p: the
            # fluid holds −(ε + φ_κ)∇p^{n+1} + φ_κ∇p^n, φ_κ = Σ_i K_i κ_i V_i (docs/coupling.md)
            s_sub = s_i * (1.0 + c_i)
            kappa = np.where(theta & (b_sub > 0),
                             1.0 - st.mass * s_sub / (np.maximum(b_sub, 1e-300) * dt_fluid), 0.0)
            kappa = np.clip(kappa, 0.0, 1.0)
            t0 = time.perf_counter()
            phi_kappa = self.projector.project(st.x, st.radius, drag_coefficient=kappa * st.volume,
                                               **self._ids(st))
            self.timings["projection"] += time.perf_counter() - t0
            solver.pressure_weight.x.array[:] = phi_kappa.beta.x.array
            self._grad_p.interpolate(self._grad_p_expr)                # ∇p^n
            solver.force.x.array[:] = (phi_kappa.beta.x.array[:, None]
                                       * self._grad_p.x.array.reshape(-1, self.gdim)).ravel()
        fields = self._project(w, gamma / dt_fluid)
        self._set_fluid_fields(fields)
        if pressure:
            solver.fields_updated(eps=False, beta=False, vp=False, force=True)
            # (∇p^n)~ with the kernel of t^{n+1}, the one ∫φ_κ∇p^n is taken with (exact ledger)
            gp_n = self._pad(self.projector.kernel_average(self._grad_p))
        elif self.model == "A" and solver.pressure_weight.x.array.any():
            solver.pressure_weight.x.array[:] = 0.0
            solver.force.x.array[:] = 0.0
        # 3. the fluid step with the grains' response folded into the implicit drag
        info, u_new, gp_new = self._fluid_step(dt_fluid)
        # 4. the grains' velocity follows the new fluid: v_i += s_i (ũ_i^{n+1} − ũ_i^n), and in model A the
        # response to the new pressure force, (s'_i/β'_i) ΔF_i with ΔF_i = −V_i Δ(∇p)~_i; the ledger
        t0 = time.perf_counter()
        v_before = st.v.copy()
        v_new = v_before + s_i[:, None] * (u_new - self._u_tilde)
        if pressure:
            d_force = np.where(theta[:, None], -st.volume[:, None] * (gp_new - gp_n), 0.0)
            v_new += (s_sub / np.maximum(b_sub, 1e-300))[:, None] * d_force
        self._set_velocity(st, v_new)
        correction = st.mass[:, None] * (v_new - v_before)    # measured on the grains [N s]
        self._last_exchange = (impulse, self._last_exchange[1], correction, dt_fluid)
        # the fluid's exchange: the drag, less the explicit force, plus the implicit ∫φ_κ∇p^{n+1}
        loss = dt_fluid * (self._integral(self._drag_forms) - self._integral(self._force_forms))
        if pressure:
            loss += dt_fluid * self._integral(self._kappa_forms)
            # the grains' drag gain: J + correction − (the direct pressure impulse of ΔF, Δt_f ΔF)
            correction = correction - dt_fluid * d_force
            pressure_sum = pressure_sum + self._gsum(d_force)   # the grains' pressure force is F^{n+1}
        gained = self._gsum(impulse) + self._gsum(correction)
        return self._close_step(dt_fluid, loss, gained, pressure_sum, u_new, gp_new, beta_i, info, fields, t0)

    def _rebalance(self) -> None:
        """New balanced slabs when one rank owns more than REBALANCE_IMBALANCE × N/P grains (collective).

        Between the sub-cycle and the projection of the step, so that the arrays carried through the
        sub-cycle move with the grains (`DistributedSimulation.rebalance`) and the projection that follows
        sees the new owners: a collapse moves its grains from the column into the runout, off the slabs
        balanced at the release.
        """
        sim = self.sim
        n_max = self._comm.allreduce(sim.n_owned, op=MPI.MAX)
        if n_max > REBALANCE_IMBALANCE * sim.n_particles / self._comm.Get_size():
            sim.rebalance()
            self.n_rebalances += 1

    def distributed_stats(self) -> dict[str, Any] | None:
        """Per rank (collective): owned grains, visitors, migrations, slab and time split; None if replicated.

        The visitors are the grains its mesh cells received for the projection; the time split is the
        coupling's `timings` [s] on that rank.
        """
        if not self.distributed:
            return None
        sim, ex = self.sim, self.projector.exchange
        mine = {**sim.stats(), "n_visitors": 0 if ex is None else ex.n_visitors,
                "n_rebalances": self.n_rebalances, "timings_s": dict(self.timings)}
        return {"per_rank": self._comm.allgather(mine)}

    def _close_step(self, dt_fluid: float, loss: np.ndarray, gained: np.ndarray, pressure_sum: np.ndarray,
                    u_new: np.ndarray, gp_new: np.ndarray, beta_i: np.ndarray, info: Any, fields: Any,
                    t0: float) -> dict[str, Any]:
        """Book the step in the ledger (both exchanges), keep ũ, (∇p)~ and β_i for the next, report the step.

        Args:
            dt_fluid: the fluid step Δt_f [s].
            loss: the fluid's exchanged momentum over the step [N s].
            gained: the grains' exchanged momentum over the step [N s].
            pressure_sum: Σ_i of the grains' pressure force (model A) [N].
            u_new: ũ_i^{n+1} at the grains [m/s].
            gp_new: (∇p^{n+1})~_i at the grains [Pa/m].
            beta_i: the grains' drag coefficients β_i of the step [kg/s].
            info: the fluid step's StepInfo.
            fields: the projection of the step (its φ report).
            t0: the start of the ledger's timer (perf_counter) [s].
        """
        if self.model == "A":
            self.ledger.pressure_fluid += dt_fluid * self._integral(self._pressure_forms)
            self.ledger.pressure_particles += dt_fluid * pressure_sum
        self.ledger.fluid_loss += loss
        self.ledger.particle_gain += gained
        self.ledger.pending = self._gsum(self._debt)
        self._u_tilde, self._gp_tilde = u_new, gp_new
        self._beta_i = beta_i
        self.n_steps += 1
        self.timings["other"] += time.perf_counter() - t0
        return {"t": self.solver.t, "mass_residual": info.mass.residual,
                "phi_peak": fields.report.phi_peak, "phi_peak_location": fields.report.phi_peak_location,
                "n_above_phi_max": fields.report.n_exceeding, "linear_iterations": info.linear_iterations}

    def _fluid_step(self, dt_fluid: float) -> tuple[Any, np.ndarray, np.ndarray]:
        """The fluid step to t + Δt_f, timed, and the new ũ_i and (∇p)~_i at the grains.

        Raises:
            CouplingUnstable: a non-finite fluid velocity or pressure gradient at a grain.
        """
        solver = self.solver
        info = solver.step(dt_fluid)
        self.timings["fluid_assembly"] += info.assemble_time
        self.timings["fluid_solve"] += info.solve_time
        u_new, gp_new = self._fluid_at_particles()
        if not (np.all(np.isfinite(u_new)) and np.all(np.isfinite(gp_new))):
            raise CouplingUnstable(f"non-finite fluid velocity or pressure at t = {solver.t:.6g} s")
        return info, u_new, gp_new

    def _explicit_force(self, fields) -> None:
        """Explicit drag: the fluid gets f = Σ_i K_i β_i (v̄_i − ũ_i^n) (B_v of the relative velocity), no β.

        Its integral is Σ_i β_i (v̄_i − ũ_i^n) = −Σ_i J_i/Δt_f: exactly the drag impulse the grains received.
        """
        s = self.solver
        s.force.x.array[:] = fields.beta_v.x.array
        s.beta.x.array[:] = 0.0
        s.fields_updated(eps=False, beta=True, vp=False, force=True)

    # -- checkpoint and restart (vansfem.runs.checkpoint) -------------------------------------------
    _LEDGER = ("fluid_loss", "particle_gain", "pending", "pressure_fluid", "pressure_particles")
    _GRAIN_ARRAYS = ("u_tilde", "gp_tilde", "debt", "beta_i", "v_ref")
    """The per-grain arrays of the checkpoint (attributes ``_<name>``, one row per grain of `_grains`)."""

    def _grain_arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, "_" + k) for k in self._GRAIN_ARRAYS}

    def state_dict(self) -> dict[str, Any]:
        """The coupling's own state beyond the solver, the projector and the DEM (npz-storable).

        The exchange ledger, the deferred correction owed to each grain (``debt``), the fluid the next
        sub-cycle uses (ũ_i and (∇p)~_i of t^n: the lagged pressure force), β_i of the last step, v̄_i
        of the last sub-cycle (the implicit exchange's continuity predictor), the step and rebalance
        counts, the one-time warnings already given and the wall-time split of the summary (this rank's).
        The solver's and the projector's states are their own `state_dict`s.

        On the distributed DEM (collective) the per-grain arrays are gathered on rank 0 by global id
        (`vansfem.coupling.exchange.gather_by_id`): there they have the replicated run's layout (rows in
        global-id order, plus ``grain_ids``); the other ranks' dicts hold the rest only. The ledger's
        sums are global on every rank.
        """
        out: dict[str, Any] = {f"ledger.{k}": getattr(self.ledger, k).copy() for k in self._LEDGER}
        if self.distributed:
            grains = gather_by_id(self._comm, self.sim.global_ids, self._grain_arrays())
            if grains is not None:
                out["grain_ids"] = grains.pop("ids")
                out.update(grains)
        else:
            out.update({k: v.copy() for k, v in self._grain_arrays().items()})
        out.update({"n_steps": int(self.n_steps), "n_rebalances": int(self.n_rebalances),
                    "warned": int(self._warned), "warned_re": int(self._warned_re)})
        out.update({f"timings.{k}": float(v) for k, v in self.timings.items()})
        return out

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (the same grains: N checked).

        On the distributed DEM (collective; the DEM restored first): rank 0's dict holds the per-grain
        arrays, which go to the grains' owners now (`vansfem.coupling.exchange.scatter_by_id`), and the
        projector's saved routing is matched to the owners' order (`Projector.restore_routing`).
        """
        if self.distributed:
            comm = self._comm
            n = self.sim.n_particles
            grains = None
            msg = None
            if comm.Get_rank() == 0:
                saved = np.asarray(d.get("debt", np.zeros((0, 3)))).shape
                if saved != (n, 3):
                    msg = f"coupling checkpoint of {saved[0]} grains, this run has {n}"
                grains = {"ids": np.asarray(d.get("grain_ids", np.zeros(0, np.int64)), dtype=np.int64),
                          **{k: np.asarray(d[k], dtype=float) for k in self._GRAIN_ARRAYS if k in d}}
            msg = comm.bcast(msg, root=0)
            if msg is not None:
                raise ValueError(msg)
            mine = scatter_by_id(comm, self.sim.global_ids, grains)
            self.projector.restore_routing(self.sim.global_ids)
        else:
            n = self.sim.n_particles
            saved = np.asarray(d["debt"]).shape
            if saved != (n, 3):
                raise ValueError(f"coupling checkpoint of {saved[0]} grains, this run has {n}")
            mine = d
        for k in self._LEDGER:
            setattr(self.ledger, k, np.array(d[f"ledger.{k}"], dtype=float))
        for k in self._GRAIN_ARRAYS:
            setattr(self, "_" + k, np.array(mine[k], dtype=float))
        self.n_steps = int(d["n_steps"])
        self.n_rebalances = int(d.get("n_rebalances", 0))
        self._warned = bool(d["warned"])
        self._warned_re = bool(d["warned_re"])
        for k in self.timings:
            self.timings[k] = float(d.get(f"timings.{k}", 0.0))
