"""Run a granular collapse described by a :class:`~vansfem.runs.scene.Scene`: dry DEM or VANS/DEM.

`run_collapse` prepares (or loads) the column, builds the DEM and, when the scene has a fluid, the
mesh, the VANS solver, the projector and the coupling; releases the gate at t = 0; runs to rest; and
writes everything into one folder: ``scene.toml`` (the scene as run), ``si.json`` (its SI values),
``timeseries.csv`` and ``timeseries_profiles.csv`` (diagnostics, flushed row by row),
``collapse.png`` (the layout of the seed's figure 7), ``paraview/`` (particles, .pvd),
``fluid/u.bp`` and ``fluid/fields.bp`` (VTX of u; p, p̃, ε), ``pressure_snapshots.png`` (figure 8)
and ``summary.json`` (runout, T95, n_particles, n_ranks, wall_time_s, code version, time split). A
scene without fluid never imports dolfinx. A run that goes unstable stops with a message; everything
written so far is kept and the summary says so.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dem.contact import ContactModel
from dem.diagnostics import CollapseGeometry, TimeSeriesRecorder, load_profiles, plot_collapse, t95
from dem.output import ParaViewWriter
from dem.packing import ColumnSpec, prepare_column
from dem.simulation import Simulation, SimulationUnstable
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall
from vansfem.runs.progress import Progress
from vansfem.runs.scene import PHI_DENSE, Scene
from vansfem.runs.si import SIValues

REUSE_TOLERANCE = 0.01
"""A grain keeps its projection weights while it stays within 0.01 d of where they were computed
(`Projector(reuse_tolerance=...)`): most of a collapsing column is static at any time; docs/coupling.md
gives the measured effect."""

__all__ = ["REUSE_TOLERANCE", "CollapseSetup", "FluidHalf", "code_version", "contact_model", "prepare",
           "run_collapse"]


def code_version() -> str:
    """``git describe`` of the source tree (or "unknown")."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, cwd=Path(__file__).resolve().parent, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def contact_model(scene: Scene, si: SIValues) -> ContactModel:
    """The contact law of a scene: k_n from the overlap under the column's (buoyant) weight.

    A contact carrying the weight of the column over one grain's footprint, F = Δρ φ_i g H_i d², overlaps
    by max_overlap·d: k_n = Δρ φ_i g H_i d / max_overlap (Δρ = ρ_p − ρ_f, ρ_p when dry).
    """
    c, p = scene.contact, scene.particles
    drho = si.rho_p - si.rho_f
    k_n = drho * p.solid_fraction * si.g * si.H_i * si.d / c.max_overlap
    if c.law == "hertz":
        raise ValueError("contact.law = 'hertz' is not supported by scenes yet: allowed 'linear'")
    return ContactModel(law="linear", stiffness_normal=k_n, restitution=c.restitution,
                        friction=c.friction)


@dataclass
class CollapseSetup:
    """The prepared pieces of a collapse run."""

    scene: Scene
    si: SIValues
    contact: ContactModel
    column: Any
    sim: Simulation
    geometry: CollapseGeometry
    n_sub: int = 1
    """DEM steps per fluid step (1 for a dry scene)."""


def prepare(scene: Scene, comm: Any = None, log=print, cache: bool | str = True) -> CollapseSetup:
    """Column (rank 0 prepares or loads it, then broadcasts), DEM domain with the gate, Simulation."""
    si = scene.si()
    contact = contact_model(scene, si)
    p, g = scene.particles, scene.geometry
    spec = ColumnSpec(aspect_ratio=g.aspect_ratio, length=g.column_length, depth=g.depth,
                      phi=p.solid_fraction, diameter=p.diameter, density=p.density,
                      polydispersity=p.polydispersity, seed=p.seed,
                      gravity=si.g * (1.0 - si.rho_f / si.rho_p))
    rank = 0 if comm is None else comm.rank
    column = prepare_column(spec, contact, cache=cache, progress=log) if rank == 0 else None
    if comm is not None and comm.size > 1:
        column = comm.bcast(column, root=0)
    log(f"column: N = {column.n_particles}, phi_i = {column.phi:.4f}, Z = {column.coordination:.2f}")
    L_i, L_x, L_y, L_z = si.L_i, si.L_x, si.L_y, si.L_z
    gate = PlaneWall(name="gate", point=np.array([L_i, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]))
    domain = Domain.box([0.0, 0.0, 0.0], [L_x, L_y, L_z], periodic=(False, False, True),
                        extra_walls=(gate,))
    state = ParticleState.from_arrays(column.state.x, column.state.radius, column.state.density)
    sim = Simulation(state, contact, domain, gravity=(0.0, -si.g, 0.0),
                     dt_safety=scene.contact.dt_safety)
    n_sub = 1
    if scene.fluid.enabled:
        # the DEM step t_c/dt_safety, shortened so that N_sub steps fill one fluid step exactly
        n_sub = max(1, math.ceil(si.dt_fluid / sim.dt - 1e-9))
        sim.dt = si.dt_fluid / n_sub
    geometry = CollapseGeometry(L_i=L_i, H_i=si.H_i, d=si.d, g=si.g, L_x=L_x, L_z=L_z)
    return CollapseSetup(scene, si, contact, column, sim, geometry, n_sub)


class FluidHalf:
    """The fluid half of a VANS/DEM collapse (imports dolfinx)."""

    def __init__(self, setup: CollapseSetup, comm: Any, out: Path | None) -> None:
        import dolfinx_solver  # noqa: F401

        from meshes.collapse import collapse_box_2d, collapse_box_3d
        from vansfem.coupling.projection import Projector
        from vansfem.coupling.step import VANSDEMCoupling
        from vansfem.vans import petsc_options
        from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure
        from vansfem.vans.closures import DragLaw, ViscosityLaw
        from vansfem.vans.solver import VANSSolver

        si, f = setup.si, setup.scene.fluid
        d = si.d
        if f.dimension == "2d":
            tm = collapse_box_2d(comm, si.L_x, si.L_y, f.cell_size * d)
            gravity = (0.0, -si.g)
            bcs = [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)]
            spanwise, periodic = si.L_z, None
        else:
            tm = collapse_box_3d(comm, si.L_x, si.L_y, si.L_z, f.cell_size * d,
                                 f.cell_depth * d)
            gravity = (0.0, -si.g, 0.0)
            # the fluid is not periodic in z (no periodic constraint in the VANS solver yet): free slip
            bcs = [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0),
                   FreeSlip("back"), FreeSlip("front")]
            spanwise, periodic = None, None
        viscosity = (ViscosityLaw("constant") if f.viscosity_order == 0
                     else ViscosityLaw("series", order=f.viscosity_order))
        # MUMPS with 100 % extra workspace: badly scaled saddle points (a vanishing fluid) need pivoting
        options = {**petsc_options.named("mumps"), "mat_mumps_icntl_14": 100}
        self.solver = VANSSolver(tm, bcs, rho=si.rho_f, eta=si.eta, gravity=gravity,
                                 model=f.model, convection="extrapolated" if f.inertia else "none",
                                 viscosity=viscosity, particle_element=("DG", 0), solver=options)
        # centroid rule for the Gaussian weights: DG0 cell averages converge at rate 2 with it and it is
        # 1.7x cheaper than the degree-2 rule (docs/projection.md)
        self.projector = Projector(tm.mesh, kernel=f.kernel,
                                   width=f.kernel_width * d if f.kernel == "gaussian" else None,
                                   spanwise_depth=spanwise, space="DG0", periodic_lengths=periodic,
                                   quadrature_degree=1, reuse_tolerance=REUSE_TOLERANCE * d,
                                   phi_max=PHI_DENSE, warn=False)
        n_sub = setup.n_sub
        self.coupling = VANSDEMCoupling(setup.sim, self.solver, self.projector,
                                        DragLaw("lacaze", xi=f.drag_exponent), rho_f=si.rho_f,
                                        eta=si.eta, n_sub=n_sub,
                                        reynolds_correction=f.reynolds_correction, deps_dt=f.deps_dt)
        self.n_sub = n_sub
        self.mesh = tm.mesh
        self.volume = si.L_x * si.L_y * (si.L_z if f.dimension == "3d" else 1.0)
        self.out = out
        self.si = si
        self._writer = None
        self._snapshots: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def initialise(self) -> None:
        """Project the column at rest and solve the initial (hydrostatic) fluid."""
        self.coupling.initialise(steady=True)

    def step(self) -> dict[str, Any]:
        """One fluid step Δt_f with its DEM sub-cycle."""
        return self.coupling.step(self.si.dt_fluid)

    def write(self, t: float) -> None:
        """A VTX frame of u, p, p̃ and ε in ``fluid/`` (all ranks take part)."""
        if self.out is None:
            return
        if self._writer is None:
            from vansfem.vans.io import VANSWriter

            self._writer = VANSWriter(self.solver, self.out / "fluid", H_i=self.si.H_i,
                                      L_y=self.si.L_y)
        self._writer.write(t)

    def snapshot(self, t_star: float) -> None:
        """Keep p̃ and u at the P1 dofs (gathered on rank 0) for the figure-8 panels."""
        from vansfem.vans.io import reduced_pressure

        s, si = self.solver, self.si
        n_own = s.Q.dofmap.index_map.size_local
        xy = s.Q.tabulate_dof_coordinates()[:n_own, :2]
        pt = reduced_pressure(s.p.x.array[:n_own], si.rho_f, si.g, si.L_y, si.H_i, xy[:, 1])
        from dolfinx import fem

        Vq = fem.functionspace(self.mesh, ("Lagrange", 1, (self.mesh.geometry.dim,)))
        u1 = fem.Function(Vq)
        u1.interpolate(s.u)
        uv = u1.x.array.reshape(-1, self.mesh.geometry.dim)[:n_own, :2]
        comm = self.mesh.comm
        parts = comm.gather((xy, pt, uv), root=0)
        if comm.rank == 0:
            xy = np.concatenate([q[0] for q in parts])
            pt = np.concatenate([q[1] for q in parts])
            uv = np.concatenate([q[2] for q in parts])
            self._snapshots.append((t_star, xy, pt, uv))

    def plot_snapshots(self, path: Path, profiles, L_i: float, H_i: float) -> Path | None:
        """Figure 8: p̃ (colour), velocity (arrows) and h(x, t) (line) at the snapshot times (rank 0)."""
        if not self._snapshots:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = len(self._snapshots)
        fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n), squeeze=False)
        lim = max(float(np.abs(s[2]).max()) for s in self._snapshots) or 1.0
        for ax, (ts, xy, pt, uv) in zip(axes[:, 0], self._snapshots, strict=True):
            tc = ax.tricontourf(xy[:, 0] / L_i, xy[:, 1] / L_i, pt, levels=21, cmap="RdBu_r",
                                vmin=-lim, vmax=lim)
            stride = max(1, len(xy) // 400)
            ax.quiver(xy[::stride, 0] / L_i, xy[::stride, 1] / L_i, uv[::stride, 0], uv[::stride, 1],
                      width=0.002)
            if profiles is not None:
                t_p, x_p, h_p = profiles
                k = int(np.argmin(np.abs(t_p - ts)))
                ax.plot(x_p, h_p[k] * H_i / L_i, "k-", lw=1.2)
            ax.set_aspect("equal")
            ax.set_ylabel("y / L_i")
            ax.set_title(f"t sqrt(g/H_i) = {ts:.2f}", fontsize=9)
            fig.colorbar(tc, ax=ax, label="p~", shrink=0.8)
        axes[-1, 0].set_xlabel("x / L_i")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    def close(self) -> None:
        """Close the VTX file."""
        if self._writer is not None:
            self._writer.close()


def start_run(scene: Scene, out: str | Path | None, rank: int,
              log=None) -> tuple[Path, dict[str, float], Any]:
    """Create the output folder, store the scene and its SI values beside the outputs, log them.

    ``log`` None prints on rank 0. Returns the folder, ``scene.si()`` and the log callable.
    """
    if log is None:
        def log(*a, **k):
            if rank == 0:
                print(*a, **k, flush=True)

    folder = Path(scene.output.folder if out is None else out)
    if rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "scene.toml").write_text(scene.to_toml())
    si = scene.si()
    log("scene " + scene.name + ": " + ", ".join(f"{k} = {v:.6g}" for k, v in si.as_dict().items()))
    if rank == 0:
        (folder / "si.json").write_text(json.dumps(si.as_dict(), indent=2))
    return folder, si, log


def march(advance, record, rows: list[dict[str, float]], scene: Scene, si: SIValues, bar, sim,
          log, max_steps: int | None = None) -> tuple[str, int]:
    """Advance and record until the collapse is at rest, ``time.end_time`` or ``max_steps`` fluid steps.

    ``advance()`` runs one record interval and returns the fluid steps it took; ``record()`` appends
    and returns the diagnostics row. At rest: t√(g/H_i) ≥ 2, the front moved < 0.1 d over the last
    time unit and E_k/E_p⁰ < ``time.rest_energy``. A run that goes unstable stops with a message and
    keeps everything written so far. Returns the status and the number of fluid steps.
    """
    status = "at rest"
    n_fluid = 0
    try:
        while True:
            n_fluid += advance()
            row = record()
            if not math.isfinite(row["E_k"]):
                raise SimulationUnstable(f"kinetic energy is {row['E_k']} at t = {sim.time:.4g} s")
            t_star = row["t_star"]
            bar.update(t_star, sim.n_steps)
            back = [r for r in rows if r["t_star"] >= t_star - 1.0]
            front_still = (max(r["X_f"] for r in back) - min(r["X_f"] for r in back)) < 0.1 * si.d
            if t_star >= 2.0 and front_still and row["ek_star"] < scene.time.rest_energy:
                break
            if t_star >= scene.time.end_time:
                status = f"stopped at t sqrt(g/H_i) = {scene.time.end_time:g} (not at rest)"
                break
            if max_steps is not None and n_fluid >= max_steps:
                status = f"stopped after {n_fluid} fluid steps (not at rest)"
                break
    except Exception as exc:  # noqa: BLE001 — every failure keeps what was written
        # CouplingUnstable by name: a dry run must not import vansfem.coupling.step (and dolfinx)
        unstable = isinstance(exc, SimulationUnstable) or type(exc).__name__ == "CouplingUnstable"
        if not unstable:
            raise
        status = f"unstable: {exc}"
        log(f"the run went unstable and was stopped; everything written so far is kept: {exc}")
    return status, n_fluid


def collapse_series(rows: list[dict[str, float]], si: SIValues,
                    t_unit: float) -> tuple[dict[str, np.ndarray], float, float]:
    """The recorded rows as arrays, the runout (X_f − L_i)/L_i and T95·√(g/H_i) at the end."""
    series = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    runout = float(series["runout"][-1])
    return series, runout, t95(series["t"], series["X_f"], si.L_i) / t_unit


def run_collapse(scene: Scene, out: str | Path | None = None, *, progress: bool = True,
                 cache: bool | str = True, snapshot_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0),
                 log=None) -> dict[str, Any]:
    """Run the collapse of ``scene`` to rest (or to ``time.end_time``); return the summary.

    Args:
        scene: the validated scene.
        out: output folder (default ``scene.output.folder``); None-like "" writes nothing.
        progress: print a progress line (rank 0).
        cache: the column cache (see :func:`dem.packing.prepare_column`).
        snapshot_times: t√(g/H_i) of the p̃/velocity snapshots (figure 8).
        log: a print-like callable (default: print on rank 0).
    """
    wall0 = time.perf_counter()
    comm = None
    if scene.fluid.enabled:
        import dolfinx_solver  # noqa: F401
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    rank = 0 if comm is None else comm.rank
    n_ranks = 1 if comm is None else comm.size
    folder, si, log = start_run(scene, out, rank, log)
    setup = prepare(scene, comm, log, cache)
    sim, geometry = setup.sim, setup.geometry
    t_unit = geometry.time_unit
    fluid = FluidHalf(setup, comm, folder) if scene.fluid.enabled else None
    if fluid is not None:
        log(f"fluid: {fluid.solver.num_dofs} dofs, dt_f = {si.dt_fluid:.4g} s, "
            f"N_sub = {fluid.n_sub}, dt_p = {sim.dt:.4g} s")
        fluid.initialise()
    else:
        log(f"dry DEM: dt = {sim.dt:.4g} s")
    sim.remove_wall("gate")

    record_every = 0.05 * t_unit
    frame_every = scene.time.end_time * t_unit / max(scene.output.frames, 1)
    steps_per_record = (max(1, round(record_every / si.dt_fluid)) if fluid is not None
                        else max(1, round(record_every / sim.dt)))
    recorder = (TimeSeriesRecorder(folder / "timeseries.csv", geometry,
                                   extra_columns=("contacts", "mass_residual")) if rank == 0 else None)
    writer = ParaViewWriter(folder / "paraview", "particles") if rank == 0 else None
    bar = Progress(scene.time.end_time, label=scene.name, enabled=progress and rank == 0)
    rows: list[dict[str, float]] = []
    next_frame = 0.0
    snaps = list(snapshot_times)
    t_output = 0.0
    mass_residual = 0.0
    above_phi_max: list = [0, None, None, None]   # most cells above φ_max, at t√(g/H_i), peak, where

    def record() -> dict[str, float]:
        nonlocal next_frame, t_output
        t0 = time.perf_counter()
        row = {}
        if rank == 0:
            row = recorder.record_state(sim.time, sim.state, step=sim.n_steps, contacts=sim.contacts(),
                                        mass_residual=mass_residual)
        if comm is not None:
            row = comm.bcast(row, root=0)
        rows.append(row)
        if sim.time >= next_frame - 1e-12 * t_unit:
            if rank == 0:
                writer.write_state(sim.time, sim.state)
            if fluid is not None:
                fluid.write(sim.time)
            next_frame += frame_every
        while fluid is not None and snaps and row["t_star"] >= snaps[0] - 1e-9:
            fluid.snapshot(snaps.pop(0))
        t_output += time.perf_counter() - t0
        return row

    def advance() -> int:
        nonlocal mass_residual
        if fluid is None:
            sim.step(steps_per_record)
            return 0
        for _ in range(steps_per_record):
            info = fluid.step()
            if info["n_above_phi_max"] > above_phi_max[0]:
                # the projected φ above random close packing: said, not clipped
                above_phi_max[:] = [info["n_above_phi_max"], sim.time / t_unit,
                                    info["phi_peak"], info["phi_peak_location"].tolist()]
            # fluid volume lost in the step, relative to the volume of the domain
            mass_residual = abs(info["mass_residual"]) * si.dt_fluid / fluid.volume
        return steps_per_record

    record()
    status, _ = march(advance, record, rows, scene, si, bar, sim, log)
    bar.close(rows[-1]["t_star"])
    if rank == 0:
        recorder.close()
        writer.write_state(sim.time, sim.state)
    series, runout, T95 = collapse_series(rows, si, t_unit)
    wall = time.perf_counter() - wall0
    timings: dict[str, float] = {"output": t_output}
    if fluid is not None:
        timings.update(fluid.coupling.timings)
        fluid.close()
    else:
        timings["dem"] = wall - t_output
    summary: dict[str, Any] = {
        "scene": scene.name,
        "status": status,
        "runout": runout,
        "T95": T95,
        "n_particles": setup.column.n_particles,
        "n_ranks": n_ranks,
        "wall_time_s": wall,
        "phi_i": setup.column.phi,
        "coordination_i": setup.column.coordination,
        "t_end_star": float(series["t_star"][-1]),
        "n_dem_steps": sim.n_steps,
        "dt_dem": sim.dt,
        "k_n": setup.contact.stiffness_normal,
        "code_version": code_version(),
        "timings_s": timings,
        "si": si.as_dict(),
    }
    if fluid is not None:
        led = fluid.coupling.ledger
        summary.update(n_fluid_dofs=fluid.solver.num_dofs, n_sub=fluid.n_sub,
                       dt_fluid=si.dt_fluid, fluid_steps=fluid.coupling.n_steps,
                       exchange_residual=float(np.abs(led.residual).max() / led.scale),
                       pressure_lag_relative=float(np.abs(led.pressure_lag).max()
                                                   / max(np.abs(led.pressure_fluid).max(), 1e-300)),
                       max_mass_residual=float(np.abs(series["mass_residual"]).max()),
                       phi_max=PHI_DENSE,
                       cells_above_phi_max={"count": above_phi_max[0], "t_star": above_phi_max[1],
                                            "phi_peak": above_phi_max[2], "where": above_phi_max[3]})
        if above_phi_max[0]:
            log(f"the projected solid fraction exceeded phi_max = {PHI_DENSE} in up to {above_phi_max[0]} "
                f"cells (peak {above_phi_max[2]:.4f} at {above_phi_max[3]}, t sqrt(g/H_i) = "
                f"{above_phi_max[1]:.3g})")
    log(f"runout (X_f - L_i)/L_i = {runout:.3f}, T95 sqrt(g/H_i) = {T95:.3f} ({status}), "
        f"{wall:.1f} s on {n_ranks} rank(s)")
    if rank == 0:
        geo = scene.geometry
        title = (f"{scene.name}: a = {geo.aspect_ratio}, L_i/d = {geo.column_length:g}, "
                 f"L_z/d = {geo.depth:g}, phi_i = {setup.column.phi:.3f}")
        profiles = load_profiles(recorder.profile_path)
        plot_collapse(series, geometry, folder / "collapse.png", profiles=profiles, title=title)
        if fluid is not None:
            fluid.plot_snapshots(folder / "pressure_snapshots.png", profiles, si.L_i, si.H_i)
        (folder / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary
