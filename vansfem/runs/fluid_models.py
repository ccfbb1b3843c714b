"""The fluid of a collapse run behind one interface: none (dry DEM), VANS/DEM (mesoscale), IBM/DEM.

The driver (`vansfem.runs.driver`) talks to a `FluidModel` only:

* ``setup()``: the fluid's initial state with the gate closed (VANS: the hydrostatic steady state of
  the column at rest; IBM: fluid steps until the fluid carries the grains' buoyancy; dry: nothing);
* ``advance(n)``: ``n`` steps of ``step_size`` seconds (a fluid step Δt_f with its DEM sub-cycle, or
  one DEM step when dry);
* ``record()``: the model's extra columns of the time series (``extra_columns``); the fluid models also
  write the hydrodynamic force on each grain (``hydro_forces/record_<k>.npz``, `vansfem.runs.outputs`);
* ``write(t)``, ``snapshot(t_star)``: a fluid frame, a figure-8 snapshot (`vansfem.runs.figures.Snapshot`
  on rank 0, None elsewhere or when there is no fluid);
* ``summary()``, ``timings()``: the model's entries of summary.json;
* ``finish()``: close its files.

The VANS and IBM models import dolfinx; the dry model does not. Choose one with `make_fluid_model`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dem.simulation import SimulationUnstable
from vansfem.runs.figures import Snapshot
from vansfem.runs.outputs import HydroForceWriter
from vansfem.runs.preparation import CollapseSetup
from vansfem.runs.scene import PHI_DENSE, REUSE_TOLERANCE

__all__ = ["REUSE_TOLERANCE", "DryModel", "FluidModel", "IBMModel", "VANSModel", "fluid_frames_folder",
           "fluid_model_name",
           "make_fluid_model"]

# REUSE_TOLERANCE (vansfem.runs.scene, 0.01) is the default of fluid.reuse_tolerance: a grain keeps its
# projection weights while it stays within 0.01 d of where they were computed: most of a collapsing column
# is static at any time; docs/coupling.md and docs/speed_accuracy.md give the measured effect.


def _reuse_tolerance(fluid: Any, d: float) -> float | None:
    """δ [m] of `Projector(reuse_tolerance=δ)` from fluid.reuse_tolerance [d] ("off": None, no reuse)."""
    tol = fluid.reuse_tolerance
    return None if tol in (None, "off") else float(tol) * d


@runtime_checkable
class FluidModel(Protocol):
    """What the collapse driver needs from a fluid model (module docstring)."""

    name: str
    """"none", "vans" or "ibm"."""
    extra_columns: tuple[str, ...]
    """The model's columns of timeseries.csv."""
    step_size: float
    """Seconds covered by one step of `advance`."""
    is_fluid: bool
    """Whether a step is a fluid step (counted as ``fluid_steps``)."""
    can_checkpoint: bool
    """Whether `state_dict` and `load_state_dict` restore the model exactly."""

    def setup(self) -> None:
        """The initial state with the gate closed."""

    def advance(self, n: int) -> None:
        """``n`` steps of ``step_size`` seconds."""

    def record(self) -> dict[str, float]:
        """The values of ``extra_columns`` now (the same on every rank)."""

    def write(self, t: float) -> None:
        """A fluid frame at run time t [s] (collective)."""

    def snapshot(self, t_star: float) -> Snapshot | None:
        """A figure-8 snapshot (rank 0; None elsewhere or without a fluid; collective)."""

    def summary(self) -> dict[str, Any]:
        """The model's entries of summary.json."""

    def timings(self) -> dict[str, float]:
        """Wall time split [s]."""

    def finish(self) -> None:
        """Close the model's files."""

    def state_dict(self) -> dict[str, Any]:
        """The model's state beyond the DEM (npz-storable arrays and scalars; collective)."""

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a `state_dict` (after construction, instead of `setup`)."""


def _part(d: dict[str, Any], name: str) -> dict[str, Any]:
    """The entries ``name.<key>`` of a flat state dict, as ``<key>``."""
    prefix = name + "."
    return {k[len(prefix):]: v for k, v in d.items() if k.startswith(prefix)}


def fluid_frames_folder(out: Path, comm: Any) -> Path:
    """The folder of the fluid's VTX frames: ``fluid/``, or after a resume ``fluid.resumed<k>/``.

    A resumed run finds the frames written before its checkpoint in ``fluid/`` (and in earlier
    ``fluid.resumed<k>/``): it writes its own into the next free name, so nothing written is lost.
    Decided on rank 0 and broadcast (the ranks would otherwise race on the folder they create).
    """
    name = None
    if comm.rank == 0:
        name, k = "fluid", 0
        while (out / name).exists() and any((out / name).glob("*.bp")):
            k += 1
            name = f"fluid.resumed{k}"
    return out / comm.bcast(name, root=0)


def fluid_model_name(scene) -> str:
    """The fluid model of a scene: "none" (dry), "vans" (model A or B) or "ibm"."""
    if scene.fluid.model == "ibm":
        return "ibm"
    return "vans" if scene.fluid.enabled else "none"


class _ForceRecords:
    """The per-grain hydrodynamic forces of a fluid model, written at each record (`HydroForceWriter`).

    Needs ``self.sim`` (the DEM, or the driver's view of the distributed one), ``self.mesh``, ``self.out``
    and ``self.si``. The record counter k and the release time are part of the model's checkpoint
    (`_force_state`), so that a resumed run numbers its records as the uninterrupted one.
    """

    _force_writer: HydroForceWriter | None = None
    _records = 0
    _t_release: float | None = None

    def _write_forces(self, ids: np.ndarray, F: np.ndarray, gather: bool) -> None:
        """Write this record's forces (collective when ``gather``: each rank holds its own grains' rows).

        Args:
            ids: the grains' ids of the rows of F (unless ``gather``: every grain, sorted, on rank 0).
            F: the force on each of them [N], (n, 3).
            gather: gather the rows of every rank on rank 0 (the distributed DEM).
        """
        comm = self.mesh.comm
        now = float(self.sim.time)
        if self._t_release is None:
            self._t_release = now           # the driver's first record is at the release
        if gather:
            from vansfem.coupling.exchange import gather_by_id

            got = gather_by_id(comm, ids, {"F": F})
            if got is not None:
                ids, F = got["ids"], got["F"]
        if comm.rank == 0:
            # rank 0's grains: every grain (replicated DEM, ids = 0 … N − 1 in order), or all of them sorted
            # by id after the sync
            st = self.sim.state
            if self._force_writer is None:
                self._force_writer = HydroForceWriter(self.out, 0)
            t = now - self._t_release
            self._force_writer.write(self._records, t, t / self.si.time_unit, ids, st.x, st.radius, F)
        self._records += 1

    def _force_state(self) -> dict[str, Any]:
        return {"force_records": self._records, "t_release": self._t_release}

    def _load_force_state(self, model: dict[str, Any]) -> None:
        self._records = int(model.get("force_records", 0))
        self._t_release = model.get("t_release")


class DryModel:
    """No fluid: the DEM alone, stepped at its own Δt."""

    name = "none"
    extra_columns: tuple[str, ...] = ()
    is_fluid = False
    can_checkpoint = True

    def __init__(self, setup: CollapseSetup, comm: Any = None, out: Path | None = None) -> None:
        self.sim = setup.sim
        self.step_size = setup.sim.dt
        self._dem = 0.0

    def setup(self) -> None:
        """Nothing to prepare."""

    def advance(self, n: int) -> None:
        """``n`` DEM steps."""
        t0 = time.perf_counter()
        self.sim.step(n)
        self._dem += time.perf_counter() - t0

    def record(self) -> dict[str, float]:
        """No extra columns."""
        return {}

    def write(self, t: float) -> None:
        """No fluid frame."""

    def snapshot(self, t_star: float) -> Snapshot | None:
        """No fluid snapshot."""
        return None

    def summary(self) -> dict[str, Any]:
        """Nothing beyond the driver's entries."""
        return {}

    def timings(self) -> dict[str, float]:
        """The DEM's wall time [s]."""
        return {"dem": self._dem}

    def finish(self) -> None:
        """No files."""

    def state_dict(self) -> dict[str, Any]:
        """Nothing beyond the DEM."""
        return {}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Nothing beyond the DEM."""


class VANSModel(_ForceRecords):
    """The fluid half of a VANS/DEM collapse (imports dolfinx): the 2D or 3D VANS, projector, coupling."""

    name = "vans"
    extra_columns = ("mass_residual",)
    is_fluid = True
    can_checkpoint = True

    def __init__(self, setup: CollapseSetup, comm: Any, out: Path | None) -> None:
        import dolfinx_solver  # noqa: F401

        from meshes.collapse import collapse_box_2d, collapse_box_3d
        from vansfem.coupling.projection import Projector
        from vansfem.coupling.step import VANSDEMCoupling
        from vansfem.vans import petsc_options
        from vansfem.vans.boundary import NoSlip, Pressure
        from vansfem.vans.closures import closure_laws
        from vansfem.vans.solver import VANSSolver

        si, f = setup.si, setup.scene.fluid
        d = si.d
        if f.dimension == "2d":
            tm = collapse_box_2d(comm, si.L_x, si.L_y, f.cell_size * d)
            gravity = (0.0, -si.g)
            bcs = [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)]
            spanwise = si.L_z
        else:
            tm = collapse_box_3d(comm, si.L_x, si.L_y, si.L_z, f.cell_size * d, f.cell_depth * d)
            gravity = (0.0, -si.g, 0.0)
            # periodic in z, as the DEM (the seed's spanwise geometry): back and front get no condition
            bcs = [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)]
            spanwise = None
        drag, viscosity = closure_laws(f)
        # MUMPS with 100 % extra workspace: badly scaled saddle points (a vanishing fluid) need pivoting
        # (MUMPS's AMF ordering factorises the 2D boxes with a third fewer flops, but its round-off moved
        # the demo's T95 outside the regression tolerance: not used, docs/vans.md)
        options = {**petsc_options.named("mumps"), "mat_mumps_icntl_14": 100}
        # the LU factors are kept while GMRES on them converges in <= 6 iterations (reuse_preconditioner:
        # (fluid_assembly + fluid_solve)/dem 0.69 -> 0.52 in the demo, docs/vans.md); the matrix they came
        # from is checkpointed, so a run stopped by a signal and resumed ends as the uninterrupted one
        # (tests/runs/test_checkpoint.py, tests/vans/test_reuse.py)
        self.solver = VANSSolver(tm, bcs, rho=si.rho_f, eta=si.eta, gravity=gravity,
                                 model=f.model, convection="extrapolated" if f.inertia else "none",
                                 viscosity=viscosity, particle_element=("DG", 0), solver=options,
                                 reuse_preconditioner=True,
                                 periodic=None if f.dimension == "2d" else (False, False, True))
        # centroid rule for the Gaussian weights: DG0 cell averages converge at rate 2 with it and it is
        # 1.7x cheaper than the degree-2 rule (docs/projection.md). In 3D the seed's cells are 10 d deep
        # for a kernel of width d: one point per cell samples the kernel sum instead of averaging it
        # (the seed's column at rest: peak φ 0.739 against 0.667 with the degree-2 rule and 0.634 in 2D,
        # docs/coupling.md "3D: periodic in z"), so 3D takes the degree-2 rule
        self.projector = Projector(tm.mesh, kernel=f.kernel,
                                   width=f.kernel_width * d if f.kernel == "gaussian" else None,
                                   spanwise_depth=spanwise, space="DG0",
                                   periodic_lengths=None if f.dimension == "2d" else (None, None, si.L_z),
                                   quadrature_degree=1 if f.dimension == "2d" else 2,
                                   reuse_tolerance=_reuse_tolerance(f, d),
                                   phi_max=PHI_DENSE, warn=False, distributed=setup.distributed)
        # the distributed DEM: the coupling steps it itself; the driver reads it through
        # `preparation.DistributedRunDEM` (synced at each record)
        self.coupling = VANSDEMCoupling(getattr(setup.sim, "dem", setup.sim), self.solver, self.projector,
                                        drag, rho_f=si.rho_f,
                                        eta=si.eta, n_sub=setup.n_sub,
                                        reynolds_correction=f.reynolds_correction, deps_dt=f.deps_dt,
                                        exchange=f.exchange)
        self.sim = setup.sim
        self.n_sub = setup.n_sub
        self.num_dofs = self.solver.num_dofs
        self.step_size = si.dt_fluid
        self.mesh = tm.mesh
        self.volume = si.L_x * si.L_y * (si.L_z if f.dimension == "3d" else 1.0)
        # the DEM step as prepared (t_c/dt_safety, shortened to fill Δt_f): the largest the DEM takes
        self.dt_particle = setup.sim.dt
        # time.cfl: the adaptive fluid step, capped by the coupling's bound 0.25 τ_p(φ = 0.64) and by the
        # record times the driver asks for (`advance_to`); the first step is time.fluid_step
        self.controller = None
        self.sub_steps: list[int] = []          # N_sub of each adaptive step
        self.last_n_sub = setup.n_sub
        if setup.scene.time.cfl is not None:
            from vansfem.vans.timestep import CFLController

            bound = setup.scene.coupling_step_bound()
            # the implicit exchange has no such bound (inf): the run's end time caps Δt_f instead, so the
            # CFL target and the record times set it
            finite = math.isfinite(bound)
            self.controller = CFLController(cfl=setup.scene.time.cfl, dt_max=bound if finite else si.t_end,
                                            dt_initial=si.dt_fluid,
                                            cap_name="coupling" if finite else "end_time")
        self.out = out
        self.si = si
        self.mass_residual = 0.0
        # most cells above φ_max, at t [s], peak φ, where
        self.above_phi_max: list = [0, None, None, None]
        self._writer = None

    def setup(self) -> None:
        """Project the column at rest and solve the initial (hydrostatic) fluid."""
        self.coupling.initialise(steady=True)

    @property
    def adaptive(self) -> bool:
        """Whether the fluid step follows a CFL target (``time.cfl``; the driver then calls `advance_to`)."""
        return self.controller is not None

    def step(self, dt_f: float | None = None) -> dict[str, Any]:
        """One fluid step Δt_f (default ``si.dt_fluid``) with its DEM sub-cycle of ⌈Δt_f/Δt_p⌉ steps.

        Returns:
            The coupling's step summary.
        """
        if dt_f is None:
            dt_f, n_sub = self.si.dt_fluid, self.n_sub
        else:
            # the DEM keeps at most its prepared step Δt_p: N_sub = ⌈Δt_f/Δt_p⌉
            n_sub = max(1, math.ceil(dt_f / self.dt_particle - 1e-9))
        info = self.coupling.step(dt_f, n_sub=n_sub)
        self.last_n_sub = n_sub
        if info["n_above_phi_max"] > self.above_phi_max[0]:
            # the projected φ above random close packing: said, not clipped
            self.above_phi_max[:] = [info["n_above_phi_max"], self.sim.time, info["phi_peak"],
                                     info["phi_peak_location"].tolist()]
        # fluid volume lost in the step, relative to the volume of the domain
        self.mass_residual = abs(info["mass_residual"]) * dt_f / self.volume
        return info

    def advance(self, n: int) -> None:
        """``n`` fluid steps."""
        for _ in range(n):
            self.step()

    def advance_to(self, t_target: float) -> int:
        """Adaptive steps (``time.cfl``) from the fluid's time to exactly ``t_target`` [s]; the step count.

        Each Δt_f comes from the `CFLController` with ``t_target`` as the next output time, so the last
        step lands on it.
        """
        ctrl, solver = self.controller, self.solver
        if ctrl is None:
            raise RuntimeError("advance_to needs time.cfl (an adaptive fluid step)")
        n = 0
        while solver.t < t_target - 1e-9 * max(self.step_size, 1e-300):
            dt_f = ctrl.next_step(solver.u, solver.t, t_next_output=t_target)
            self.step(dt_f)
            self.sub_steps.append(self.last_n_sub)
            n += 1
        return n

    def step_history(self) -> dict[str, Any]:
        """The adaptive steps for summary.json: counts per cap, Δt_f min/median/max [s and √(H_i/g)]."""
        if self.controller is None:
            return {}
        out = self.controller.summary()
        t_unit = self.si.time_unit
        for k in ("dt_min", "dt_median", "dt_max", "dt_mean", "dt_max_allowed"):
            if k in out:
                out[k + "_star"] = out[k] / t_unit
        if self.sub_steps:
            out["n_sub_min"], out["n_sub_max"] = int(min(self.sub_steps)), int(max(self.sub_steps))
        return out

    def write_step_history(self, path: Path) -> None:
        """fluid_steps.csv: t [s], Δt_f [s], CFL, the limiting cap and N_sub of every adaptive step."""
        with open(path, "w") as fh:
            fh.write("t,dt_f,cfl,limit,n_sub\n")
            for r, n in zip(self.controller.history, self.sub_steps, strict=False):
                fh.write(f"{r.t!r},{r.dt!r},{r.cfl:.6g},{r.limit},{n}\n")

    def record(self) -> dict[str, float]:
        """The relative fluid volume lost in the last step; the hydrodynamic force on each grain.

        Writes ``hydro_forces/record_<k>.npz`` (rank 0, every grain by id; gathered from the ranks on the
        distributed DEM, whose grains it syncs first): F_i [N], the force the coupling applied to grain i
        averaged over the last fluid step, `VANSDEMCoupling.hydro_force`: the drag impulse of the DEM
        sub-cycle over Δt_f, plus the force held over it (model A: the lagged pressure force −V_i (∇p^n)~_i,
        buoyancy included; model B: the buoyancy −ρ_f V_i g; both with the repayment of the deferred drag
        correction), plus the implicit exchange's velocity correction m_i Δv_i/Δt_f. At the release (no
        step yet): the force of the initial fluid, β_i (ũ_i − v_i) and the pressure force or buoyancy.
        """
        if hasattr(self.sim, "sync"):
            self.sim.sync()
        cpl = self.coupling
        if cpl.distributed:
            self._write_forces(cpl.sim.global_ids, cpl.hydro_force(), gather=True)
        else:
            F = cpl.hydro_force()
            self._write_forces(np.arange(F.shape[0]), F, gather=False)
        return {"mass_residual": self.mass_residual}

    def write(self, t: float) -> None:
        """A VTX frame of u, p, p̃ and ε in ``fluid/`` (all ranks take part)."""
        if self.out is None:
            return
        if self._writer is None:
            from vansfem.vans.io import VANSWriter

            self._writer = VANSWriter(self.solver, fluid_frames_folder(self.out, self.mesh.comm),
                                      H_i=self.si.H_i, L_y=self.si.L_y)
        self._writer.write(t)

    def snapshot(self, t_star: float) -> Snapshot | None:
        """p̃ and u at the P1 dofs (gathered on rank 0) for the figure-8 panels."""
        from dolfinx import fem

        from vansfem.vans.io import reduced_pressure

        s, si = self.solver, self.si
        n_own = s.Q.dofmap.index_map.size_local
        xy = s.Q.tabulate_dof_coordinates()[:n_own, :2]
        pt = reduced_pressure(s.p.x.array[:n_own], si.rho_f, si.g, si.L_y, si.H_i, xy[:, 1])
        Vq = fem.functionspace(self.mesh, ("Lagrange", 1, (self.mesh.geometry.dim,)))
        u1 = fem.Function(Vq)
        u1.interpolate(s.u)
        uv = u1.x.array.reshape(-1, self.mesh.geometry.dim)[:n_own, :2]
        parts = self.mesh.comm.gather((xy, pt, uv), root=0)
        if self.mesh.comm.rank != 0:
            return None
        return (t_star, *(np.concatenate([q[k] for q in parts]) for k in range(3)))

    def summary(self) -> dict[str, Any]:
        """Dofs, sub-steps, the exchange ledger, the fluid volume balance and φ above φ_max."""
        led = self.coupling.ledger
        t_unit = self.si.time_unit
        a = self.above_phi_max
        extra = {"fluid_step_history": self.step_history()} if self.adaptive else {}
        if self.coupling.distributed:
            extra["distributed_dem"] = self.coupling.distributed_stats()
        return {**extra, "n_fluid_dofs": self.num_dofs, "n_sub": self.n_sub, "dt_fluid": self.si.dt_fluid,
                "exchange_residual": float(np.abs(led.residual).max() / led.scale),
                "pressure_lag_relative": float(np.abs(led.pressure_lag).max()
                                               / max(np.abs(led.pressure_fluid).max(), 1e-300)),
                "phi_max": PHI_DENSE,
                "cells_above_phi_max": {"count": a[0], "t_star": None if a[1] is None else a[1] / t_unit,
                                        "phi_peak": a[2], "where": a[3]}}

    def timings(self) -> dict[str, float]:
        """The coupling's split: DEM, projection, fluid assembly and solve, interpolation, other [s]."""
        return dict(self.coupling.timings)

    def finish(self) -> None:
        """Close the VTX file; write fluid_steps.csv (adaptive step, rank 0)."""
        if self.adaptive and self.out is not None and self.mesh.comm.rank == 0:
            self.write_step_history(self.out / "fluid_steps.csv")
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def state_dict(self) -> dict[str, Any]:
        """The fluid's state: the solver's, the projector's and the coupling's, per rank (collective).

        ``model``: JSON of the model's own counters (the last step's volume balance, φ above φ_max);
        ``r<k>.solver.*``, ``r<k>.projector.*``, ``r<k>.coupling.*``: rank k's `VANSSolver.state_dict`,
        `Projector.state_dict` and `VANSDEMCoupling.state_dict`; ``r<k>.fingerprint``: its dofs
        (`vansfem.runs.checkpoint.dof_fingerprint`). The adaptive step (``time.cfl``): a ``controller``
        with its own ``state_dict``/``load_state_dict`` is saved under ``controller.*``; a
        `vansfem.vans.timestep.CFLController` without them by its step history and unsplit last step
        (in ``model``, with the model's ``sub_steps``); the solver's state holds the previous step
        Δtⁿ⁻¹ of the variable-step BDF2.
        """
        from vansfem.runs.checkpoint import dof_fingerprint, gather_rank_states

        local: dict[str, Any] = {"fingerprint": self._fingerprint(dof_fingerprint)}
        parts = (("solver", self.solver), ("projector", self.projector), ("coupling", self.coupling))
        for name, obj in parts:
            local.update({f"{name}.{k}": v for k, v in obj.state_dict().items()})
        out = gather_rank_states(self.mesh.comm, local)
        model: dict[str, Any] = {"mass_residual": self.mass_residual, "above_phi_max": self.above_phi_max,
                                 **self._force_state()}
        ctrl = getattr(self, "controller", None)
        if hasattr(ctrl, "state_dict"):
            out.update({f"controller.{k}": v for k, v in ctrl.state_dict().items()})
        elif ctrl is not None:
            # the adaptive step (time.cfl): the CFLController's chosen steps and its unsplit last step
            # (the growth cap of the next one), the model's N_sub per step
            model["controller"] = {"history": [[r.t, r.dt, r.cfl, r.limit] for r in ctrl.history],
                                   "unsplit": ctrl._unsplit}
        for name in ("sub_steps", "last_n_sub"):
            if hasattr(self, name):
                model[name] = getattr(self, name)
        out["model"] = json.dumps(model, default=float)
        return out

    def _fingerprint(self, fingerprint) -> str:
        return fingerprint(self.solver.V, self.solver.Q, self.projector.V)

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a `state_dict` on as many ranks and the same mesh (refused in one line otherwise)."""
        from vansfem.runs.checkpoint import check_fingerprint, dof_fingerprint, rank_state

        rank = self.mesh.comm.rank
        mine = rank_state(d, rank)
        check_fingerprint(self.mesh.comm, mine.get("fingerprint"), self._fingerprint(dof_fingerprint), "VANS")
        parts = (("solver", self.solver), ("projector", self.projector), ("coupling", self.coupling))
        for name, obj in parts:
            obj.load_state_dict(_part(mine, name))
        model = json.loads(d["model"])
        self.mass_residual = float(model["mass_residual"])
        self.above_phi_max[:] = model["above_phi_max"]
        self._load_force_state(model)
        ctrl = getattr(self, "controller", None)
        if hasattr(ctrl, "load_state_dict"):
            ctrl.load_state_dict(_part(d, "controller"))
        elif ctrl is not None:
            from vansfem.vans.timestep import StepRecord

            c = model["controller"]
            ctrl.history = [StepRecord(float(t), float(dt), float(cfl), str(lim))
                            for t, dt, cfl, lim in c["history"]]
            ctrl._unsplit = float(c["unsplit"])
        for name in ("sub_steps", "last_n_sub"):
            if name in model:
                setattr(self, name, model[name])


class IBMModel(_ForceRecords):
    """The resolved fluid of an IBM/DEM collapse: a uniform tetrahedral box, periodic in z.

    Walls x = 0, x = L_x and the floor are no-slip, the top y = L_y is traction-free (do-nothing, as the
    mesoscale demo's p = 0 outlet). Δx ≈ d/resolution on every axis (each side in the nearest whole number
    of cells, `SIValues.ibm_cells`); the penalty time τ is the scene's (`SIValues.penalty_time`, τ = Δt_f).
    ``fluid.forcing = "direct"``: the direct forcing of the fractional step (k = ``fluid.forcing_iterations``,
    explicit convection) at the convective CFL step of `vansfem.runs.si.ibm_values` (docs/ibm.md §12).
    """

    name = "ibm"
    extra_columns = ("hydro_force_y",)
    is_fluid = True
    can_checkpoint = True

    def __init__(self, setup: CollapseSetup, comm: Any, out: Path | None, warmup_steps: int = 10) -> None:
        import dolfinx_solver  # noqa: F401
        from dolfinx import mesh

        from vansfem.ibm.coupling import IBMDEMCoupling
        from vansfem.ibm.fluid import IBMFlow
        from vansfem.ibm.indicator import InterfaceModel

        si, f = setup.si, setup.scene.fluid
        self.si = si
        self.cells = list(si.ibm_cells)
        # the DEM's box (L_z is its period) in the nearest whole number of cells Δx per axis
        upper = np.array([si.L_x, si.L_y, si.L_z])
        msh = mesh.create_box(comm, [[0.0, 0.0, 0.0], upper.tolist()], self.cells, mesh.CellType.tetrahedron)
        msh.topology.create_connectivity(2, 3)
        walls = mesh.locate_entities_boundary(
            msh, 2, lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], upper[0]) | np.isclose(x[1], 0.0))
        # fractional: SOR for the velocity step — with τ = Δt_f its operator is the mass ρ/Δt_f (1 + α)
        # plus viscosity, a ratio Λ = ρΔx²/(ηΔt_f) ≥ 1 that keeps it well conditioned; measured 2–5× cheaper
        # per step than GAMG at Λ = 4–10 with mesh-independent counts (docs/ibm.md §8)
        if f.scheme == "monolithic":
            extra = {}
        elif f.forcing == "penalty":
            extra = {"scheme": f.scheme, "petsc_options": {"velocity": {"pc_type": "sor"}}}
        else:
            # direct forcing (docs/ibm.md §3): explicit convection keeps the velocity operator
            # (ρc₀/Δt)M + K constant, so it is assembled and its GAMG hierarchy built once per BDF order
            # and reused by the k + 1 solves of every step; Δt_f is the convective CFL step (si.ibm_values)
            extra = {"scheme": f.scheme, "forcing": "direct", "forcing_iterations": f.forcing_iterations,
                     "convection": "explicit" if f.inertia else "implicit"}
        self.flow = IBMFlow(msh, si.rho_f, si.eta, InterfaceModel.named(f.interface, si.sigma),
                            dt=si.dt_fluid, penalty_time=si.penalty_time, lower=[0.0, 0.0, 0.0],
                            upper=upper.tolist(), periodic=(False, False, True), noslip=walls,
                            gravity=(0.0, -si.g, 0.0), inertia=f.inertia, bdf=2, prefix="ibmcollapse_",
                            **extra)
        self.coupling = IBMDEMCoupling(self.flow, setup.sim, substeps=setup.n_sub)
        self.sim = setup.sim
        self.n_sub = setup.n_sub
        self.num_dofs = self.flow.num_dofs()
        self.step_size = si.dt_fluid
        self.mesh = msh
        self.out = out
        self.warmup_steps = int(warmup_steps)
        self.load_check: dict[str, float] = {}
        self._timings = {"coupled_step": 0.0}    # fluid step + DEM sub-cycle + forces
        self._steps = 0
        self._writers = None

    def step(self) -> None:
        """One fluid step Δt_f with its DEM sub-cycle; raises SimulationUnstable on a non-finite force."""
        cpl = self.coupling
        t0 = time.perf_counter()
        cpl.step()
        self._timings["coupled_step"] += time.perf_counter() - t0
        self._steps += 1
        if not np.all(np.isfinite(cpl.force)) or not np.all(np.isfinite(cpl.sim.state.x)):
            raise SimulationUnstable(f"non-finite force or position after fluid step {cpl.steps}")

    def buoyancy(self) -> float:
        """ρ g Σ_j V_j^α [N], the buoyancy the fluid gives the grains at rest."""
        return float(self.si.rho_f * self.si.g * np.sum(self.flow.solid_volumes))

    def setup(self) -> None:
        """Fluid steps with the gate closed until the fluid carries the grains' buoyancy to 1 %.

        The fluid starts from rest (the first step's DEM sees no buoyancy with the penalty, the buoyancy of
        the fluid at rest with the direct forcing, `IBMDEMCoupling`); at most ``warmup_steps``.
        Records the load the walls carry against the buoyant weight (``rest_load`` of the summary).
        """
        sim = self.sim
        weight = float(np.sum(sim.state.mass)) * self.si.g
        loads = []
        n_warm = 0
        for n_warm in range(1, self.warmup_steps + 1):
            self.step()
            # the walls carry the load: the floor, and by friction the back wall and the gate (Janssen)
            wf = sim.wall_forces(mean=True)
            loads.append((-float(sum(f[1] for f in wf.values())), -float(wf["y-"][1])))
            # Archimedes: step until the fluid carries the buoyancy to 1 %
            if n_warm >= 4 and abs(float(np.sum(self.coupling.force[:, 1])) / self.buoyancy() - 1) < 0.01:
                break
        if not loads:
            return
        # averaged over the second half of the warm-up: the contacts ring at t_c ~ Δt_f
        walls, floor = np.mean(loads[len(loads) // 2:], axis=0)
        buoy = self.buoyancy()
        self.load_check = {"wall_load": float(walls), "floor_load": float(floor),
                           "buoyant_weight": weight - buoy, "weight": weight, "buoyancy": buoy,
                           "hydro_force_y": float(np.sum(self.coupling.force[:, 1])), "warmup_steps": n_warm}

    def advance(self, n: int) -> None:
        """``n`` fluid steps."""
        for _ in range(n):
            self.step()

    def record(self) -> dict[str, float]:
        """The vertical hydrodynamic force on all grains [N]; the force on each grain.

        Writes ``hydro_forces/record_<k>.npz`` (rank 0; every rank holds every grain): F_j [N] of (1.4),
        the reaction of the forcing on grain j after the last fluid step (`IBMFlow.hydrodynamic_forces`:
        −∫ f_j dV − ρ V_j^α g plus the rate ρ d/dt ∫_{V_j} u), the force the next DEM sub-cycle is given.
        """
        F = self.coupling.force
        self._write_forces(np.arange(F.shape[0]), F, gather=False)
        return {"hydro_force_y": float(np.sum(F[:, 1]))}

    def _p1_fields(self):
        from dolfinx import fem

        Q1 = fem.functionspace(self.mesh, ("Lagrange", 1))
        V1 = fem.functionspace(self.mesh, ("Lagrange", 1, (3,)))
        p = fem.Function(Q1, name="p")
        p.interpolate(self.flow.w.sub(1).collapse())
        u1 = fem.Function(V1, name="u")
        u1.interpolate(self.flow.w.sub(0).collapse())
        return Q1, p, u1

    def _pressure_offset(self, xyz: np.ndarray, p: np.ndarray) -> float:
        # the monolithic solve removes the mean of p (docs/ibm.md §3): shift so that p = 0 on the top
        from mpi4py import MPI

        comm = self.mesh.comm
        top = np.isclose(xyz[:, 1], self.si.L_y)
        s = comm.allreduce(float(p[top].sum()), op=MPI.SUM)
        n = comm.allreduce(int(top.sum()), op=MPI.SUM)
        return s / max(n, 1)

    def write(self, t: float) -> None:
        """A VTX frame in ``fluid/``: u (P2) in u.bp, p and α (P1) in fields.bp."""
        if self.out is None:
            return
        from dolfinx import fem
        from dolfinx.io import VTXWriter

        flow = self.flow
        if self._writers is None:
            folder = fluid_frames_folder(self.out, self.mesh.comm)
            if self.mesh.comm.rank == 0:
                folder.mkdir(parents=True, exist_ok=True)
            self.mesh.comm.barrier()
            self._u = fem.Function(flow.V, name="u")
            self._p = fem.Function(fem.functionspace(self.mesh, ("Lagrange", 1)), name="p")
            self._writers = (VTXWriter(self.mesh.comm, folder / "u.bp", [self._u], engine="BP4"),
                             VTXWriter(self.mesh.comm, folder / "fields.bp", [self._p, flow.alpha],
                                       engine="BP4"))
        self._u.interpolate(flow.w.sub(0).collapse())
        self._p.interpolate(flow.w.sub(1).collapse())
        xyz = self._p.function_space.tabulate_dof_coordinates()
        self._p.x.array[:] -= self._pressure_offset(xyz, self._p.x.array)
        for w in self._writers:
            w.write(t)

    def snapshot(self, t_star: float) -> Snapshot | None:
        """p̃ = (p − ρ_f g(L_y − y))/(ρ_f g H_i) and u, averaged over z on the P1 nodes (rank 0), figure 8."""
        from vansfem.vans.io import reduced_pressure

        Q1, p, u1 = self._p1_fields()
        n_own = Q1.dofmap.index_map.size_local
        xyz = Q1.tabulate_dof_coordinates()
        pv = p.x.array - self._pressure_offset(xyz, p.x.array)
        si = self.si
        pt = reduced_pressure(pv, si.rho_f, si.g, si.L_y, si.H_i, xyz[:, 1])
        uv = u1.x.array.reshape(-1, 3)
        comm = self.mesh.comm
        parts = comm.gather((xyz[:n_own], pt[:n_own], uv[:n_own]), root=0)
        if comm.rank != 0:
            return None
        xyz = np.concatenate([q[0] for q in parts])
        pt = np.concatenate([q[1] for q in parts])
        uv = np.concatenate([q[2] for q in parts])
        key = np.round(xyz[:, :2] / (0.25 * si.dx)).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        cnt = np.bincount(inv)
        xy = np.stack([np.bincount(inv, xyz[:, k]) / cnt for k in range(2)], 1)
        pm = np.bincount(inv, pt) / cnt
        um = np.stack([np.bincount(inv, uv[:, k]) / cnt for k in range(2)], 1)
        return (t_star, xy, pm, um)

    def summary(self) -> dict[str, Any]:
        """Dofs, cells, sub-steps, the cost per step and the rest load of the warm-up."""
        out = {}
        if self.flow.forcing == "direct" and self.flow.slip_history:
            slip = np.asarray(self.flow.slip_history, dtype=float)
            out = {"interior_slip_max": float(np.max(slip)), "interior_slip_median": float(np.median(slip))}
        return {**out, "n_fluid_dofs": int(self.num_dofs), "cells": self.cells, "n_sub": self.n_sub,
                "forcing": self.flow.forcing, "dt_fluid": self.si.dt_fluid,
                "penalty_number": self.si.penalty_number,
                "seconds_per_fluid_step": self._timings["coupled_step"] / max(self._steps, 1),
                "rest_load": self.load_check}

    def timings(self) -> dict[str, float]:
        """The coupled step's wall time [s]."""
        return dict(self._timings)

    def finish(self) -> None:
        """Close the VTX files."""
        if self._writers is not None:
            for w in self._writers:
                w.close()
            self._writers = None

    def state_dict(self) -> dict[str, Any]:
        """The fluid's state: the IBM/DEM coupling's and the flow's per rank (collective).

        ``model``: JSON of the warm-up's rest load and the step counters; ``r<k>.coupling.*``: rank k's
        `IBMDEMCoupling.state_dict` (with `IBMFlow.state_dict`); ``r<k>.fingerprint``: its dofs.
        """
        from vansfem.runs.checkpoint import dof_fingerprint, gather_rank_states

        local: dict[str, Any] = {"fingerprint": dof_fingerprint(self.flow.V, self.flow.Q)}
        local.update({f"coupling.{k}": v for k, v in self.coupling.state_dict().items()})
        out = gather_rank_states(self.mesh.comm, local)
        out["model"] = json.dumps({"load_check": self.load_check, "timings": self._timings,
                                   "steps": self._steps, **self._force_state()}, default=float)
        return out

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a `state_dict` on as many ranks and the same mesh (refused in one line otherwise)."""
        from vansfem.runs.checkpoint import check_fingerprint, dof_fingerprint, rank_state

        rank = self.mesh.comm.rank
        mine = rank_state(d, rank)
        check_fingerprint(self.mesh.comm, mine.get("fingerprint"), dof_fingerprint(self.flow.V, self.flow.Q),
                          "IBM")
        self.coupling.load_state_dict(_part(mine, "coupling"))
        model = json.loads(d["model"])
        self.load_check = model["load_check"]
        self._timings = {k: float(v) for k, v in model["timings"].items()}
        self._steps = int(model["steps"])
        self._load_force_state(model)


def make_fluid_model(setup: CollapseSetup, comm: Any, out: Path | None, name: str | None = None,
                     **options: Any) -> FluidModel:
    """The fluid model of ``setup.scene`` (or ``name``: "none", "vans", "ibm").

    ``options`` go to the model (``warmup_steps`` for IBM). A VANS model on an IBM scene, or the
    reverse, is refused by name.
    """
    scene = setup.scene
    name = fluid_model_name(scene) if name is None else name
    own = fluid_model_name(scene)
    if name not in ("none", "vans", "ibm"):
        raise ValueError(f"fluid model = {name!r} is out of range: allowed 'none', 'vans' or 'ibm'")
    if name != own:
        raise ValueError(f"fluid model = {name!r} is out of range for fluid.model = {scene.fluid.model!r}: "
                         f"allowed {own!r}")
    if name == "none":
        return DryModel(setup, comm, out)
    if name == "vans":
        return VANSModel(setup, comm, out)
    return IBMModel(setup, comm, out, **options)
