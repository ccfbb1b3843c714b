"""Run a reduced granular collapse with the resolved IBM/DEM fluid (or VANS/DEM on the same column).

Mirror of `vansfem.runs.collapse.run_collapse` (same outputs: ``scene.toml``, ``si.json``, ``timeseries.csv``,
``timeseries_profiles.csv``, ``collapse.png`` (figure 7 layout via dem.diagnostics), ``paraview/`` (grains,
VTP), ``fluid/`` (VTX of u, p, α), ``pressure_snapshots.png`` (figure 8, span-averaged) and
``summary.json``) for the microscale model of the seed §1: `IBMFlow` (3D, periodic z) coupled to the DEM by
`IBMDEMCoupling`, τ = Δt_f (docs/ibm.md §4).

Columns smaller than `dem.packing` prepares (L_i/d < 8 or H_i/d < 6, `scene.PREPARATION_MINIMUM`) are
**cut** from the smallest preparable column of the same a, L_z, φ_i, seed and contact law: the grains
with x + r > L_i or y + r > H_i are removed (the protocol's own step 3, applied to the length too), and
the cut column relaxes with the gate closed under the buoyant weight before the run (IBM: the
buoyancy of V^α, the volume of the α profile, vansfem.ibm.indicator.solid_volume). The parent's
contact stiffness is kept (its column is taller, so the reduced column is a little stiffer than its own
1e-3 d rule); φ_i is reported for the parent (measured ≥ 2 d from every boundary) and for the whole
cut column (walls included, so lower).

``fluid_model="vans"`` runs the mesoscale VANS/DEM (vansfem.runs.collapse.FluidHalf) on the very same cut
column, for the comparison of docs/ibm.md §10.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dem.diagnostics import CollapseGeometry, TimeSeriesRecorder, load_profiles, plot_collapse
from dem.output import ParaViewWriter
from dem.packing import ColumnSpec, prepare_column
from dem.simulation import Simulation, SimulationUnstable
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall
from vansfem.runs.collapse import (
    CollapseSetup,
    code_version,
    collapse_series,
    contact_model,
    march,
    start_run,
)
from vansfem.runs.progress import Progress
from vansfem.runs.scene import PREPARATION_MINIMUM, GeometryParameters, Scene

__all__ = ["IBMHalf", "parent_scene", "prepare_reduced", "run_ibm_collapse"]


def parent_scene(scene: Scene) -> Scene:
    """The smallest column `dem.packing` prepares with the scene's a, L_z, φ_i and seed."""
    g = scene.geometry
    length = max(g.column_length, PREPARATION_MINIMUM[0], PREPARATION_MINIMUM[1] / g.aspect_ratio)
    geo = GeometryParameters(aspect_ratio=g.aspect_ratio, column_length=length, depth=g.depth,
                             tank_length=g.tank_length, tank_height=g.tank_height)
    # the same fluid step in seconds (time.fluid_step is in √(H_i/g), and H_i differs)
    time_ = dataclasses.replace(scene.time, fluid_step=scene.time.fluid_step
                                * math.sqrt(g.aspect_ratio * g.column_length / (g.aspect_ratio * length)))
    return dataclasses.replace(scene, geometry=geo, time=time_)


def prepare_reduced(scene: Scene, comm: Any = None, log=print, cache: bool | str = True,
                    relax_time: float = 1.0) -> CollapseSetup:
    """The column (cut from `parent_scene` when needed), the DEM with the gate, its sub-step.

    Args:
        scene: the reduced scene.
        comm: MPI communicator (rank 0 prepares, then broadcasts) or None.
        log: print-like.
        cache: the column cache of `dem.packing.prepare_column`.
        relax_time: t√(g/H_i) of relaxation of a cut column, gate closed, under the buoyant weight.
    """
    si = scene.si()
    parent = parent_scene(scene)
    psi = parent.si()
    contact = contact_model(parent, psi)
    p, g = parent.particles, parent.geometry
    g_buoyant = si.g * (1.0 - si.rho_f / si.rho_p)
    spec = ColumnSpec(aspect_ratio=g.aspect_ratio, length=g.column_length, depth=g.depth,
                      phi=p.solid_fraction, diameter=p.diameter, density=p.density,
                      polydispersity=p.polydispersity, seed=p.seed, gravity=g_buoyant)
    if scene.fluid.model == "ibm":
        # the IBM buoyancy acts on V^α, not on the sphere (R_o: more, R_i: less, docs/ibm.md §1): the cut
        # column relaxes under the weight it will carry in the run
        from vansfem.ibm.indicator import InterfaceModel, solid_volume

        ratio = float(solid_volume(0.5 * si.d, InterfaceModel.named(scene.fluid.interface, si.sigma))
                      / (np.pi / 6.0 * si.d ** 3))
        g_relax = si.g * (1.0 - ratio * si.rho_f / si.rho_p)
    else:
        g_relax = g_buoyant
    rank = 0 if comm is None else comm.rank
    column = prepare_column(spec, contact, cache=cache, progress=log) if rank == 0 else None
    if comm is not None and comm.size > 1:
        column = comm.bcast(column, root=0)
    L_i, H_i, L_x, L_y, L_z = si.L_i, si.H_i, si.L_x, si.L_y, si.L_z
    x, r, rho = column.state.x, column.state.radius, column.state.density
    keep = (x[:, 0] + r <= L_i) & (x[:, 1] + r <= H_i)
    cut = not bool(np.all(keep))
    gate = PlaneWall(name="gate", point=np.array([L_i, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]))

    def domain() -> Domain:
        return Domain.box([0.0, 0.0, 0.0], [L_x, L_y, L_z], periodic=(False, False, True),
                          extra_walls=(dataclasses.replace(gate),))

    state = ParticleState.from_arrays(x[keep], r[keep], np.broadcast_to(rho, r.shape)[keep])
    if cut:
        # the cut unloads the contacts near the new faces: let the column find its rest under the
        # buoyant weight (the run's DEM carries the full weight, the fluid the buoyancy)
        relax = Simulation(state, contact, domain(), gravity=(0.0, -g_relax, 0.0),
                           dt_safety=scene.contact.dt_safety)
        relax.step(max(1, math.ceil(relax_time * si.time_unit / relax.dt)))
        state = ParticleState.from_arrays(relax.state.x, relax.state.radius, relax.state.density)
    sim = Simulation(state, contact, domain(), gravity=(0.0, -si.g, 0.0),
                     dt_safety=scene.contact.dt_safety)
    n_sub = max(1, math.ceil(si.dt_fluid / sim.dt - 1e-9))
    sim.dt = si.dt_fluid / n_sub
    geometry = CollapseGeometry(L_i=L_i, H_i=H_i, d=si.d, g=si.g, L_x=L_x, L_z=L_z)
    vol = float(np.sum(4.0 / 3.0 * np.pi * state.radius**3))
    phi_cut = vol / (L_i * H_i * L_z)
    log(f"column: N = {state.n} (parent N = {column.n_particles}, L_i/d = {g.column_length:g}, "
        f"phi_i = {column.phi:.4f}), cut = {cut}, whole-column phi = {phi_cut:.4f}")
    setup = CollapseSetup(scene, si, contact, column, sim, geometry, n_sub)
    setup.phi_cut = phi_cut
    setup.n_particles = int(state.n)
    return setup


class IBMHalf:
    """The resolved fluid of an IBM/DEM collapse: a uniform tetrahedral box, periodic in z.

    Walls x = 0, x = L_x and the floor are no-slip, the top y = L_y is traction-free (do-nothing, as the
    mesoscale demo's p = 0 outlet). Δx = d/resolution on every axis (the box is rounded to whole cells).
    """

    def __init__(self, setup: CollapseSetup, comm: Any, out: Path | None) -> None:
        import dolfinx_solver  # noqa: F401
        from dolfinx import mesh

        from vansfem.ibm.coupling import IBMDEMCoupling
        from vansfem.ibm.fluid import IBMFlow
        from vansfem.ibm.indicator import InterfaceModel

        si, f = setup.si, setup.scene.fluid
        self.si = si
        dx = si.dx
        upper = np.array([si.L_x, si.L_y, si.L_z])
        cells = [max(1, round(u / dx)) for u in upper]
        msh = mesh.create_box(comm, [[0.0, 0.0, 0.0], upper.tolist()], cells, mesh.CellType.tetrahedron)
        msh.topology.create_connectivity(2, 3)
        walls = mesh.locate_entities_boundary(
            msh, 2, lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], upper[0]) | np.isclose(x[1], 0.0))
        # fractional: SOR for the velocity step — with τ = Δt_f its operator is the mass ρ/Δt_f (1 + α)
        # plus viscosity, a ratio Λ = ρΔx²/(ηΔt_f) ≥ 1 that keeps it well conditioned; measured 2–5× cheaper
        # per step than GAMG at Λ = 4–10 with mesh-independent counts (docs/ibm.md §8)
        extra = ({} if f.scheme == "monolithic"
                 else {"scheme": f.scheme, "petsc_options": {"velocity": {"pc_type": "sor"}}})
        self.flow = IBMFlow(msh, si.rho_f, si.eta, InterfaceModel.named(f.interface, si.sigma),
                            dt=si.dt_fluid, lower=[0.0, 0.0, 0.0], upper=upper.tolist(),
                            periodic=(False, False, True), noslip=walls, gravity=(0.0, -si.g, 0.0),
                            inertia=f.inertia, bdf=2, prefix="ibmcollapse_", **extra)
        self.coupling = IBMDEMCoupling(self.flow, setup.sim, substeps=setup.n_sub)
        self.n_sub = setup.n_sub
        self.num_dofs = self.flow.num_dofs()
        self.cells = cells
        self.mesh = msh
        self.out = out
        self.timings = {"coupled_step": 0.0}    # fluid step + DEM sub-cycle + forces
        self._writers = None
        self._snapshots: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def initialise(self) -> None:
        """Nothing to solve: the first fluid step starts from rest (hydrostatic after one step)."""

    def step(self) -> dict[str, Any]:
        """One fluid step Δt_f with its DEM sub-cycle; raises SimulationUnstable on a non-finite force."""
        import time as _t

        cpl = self.coupling
        t0 = _t.perf_counter()
        cpl.step()
        self.timings["coupled_step"] += _t.perf_counter() - t0
        F = cpl.force
        if not np.all(np.isfinite(F)) or not np.all(np.isfinite(cpl.sim.state.x)):
            raise SimulationUnstable(f"non-finite force or position after fluid step {cpl.steps}")
        return {"force": F}

    def buoyancy(self) -> float:
        """ρ g Σ_j V_j^α [N], the buoyancy the fluid gives the grains at rest."""
        return float(self.si.rho_f * self.si.g * np.sum(self.flow.solid_volumes))

    def _p1_fields(self):
        from dolfinx import fem

        flow = self.flow
        Q1 = fem.functionspace(self.mesh, ("Lagrange", 1))
        V1 = fem.functionspace(self.mesh, ("Lagrange", 1, (3,)))
        p = fem.Function(Q1, name="p")
        p.interpolate(flow.w.sub(1).collapse())
        u1 = fem.Function(V1, name="u")
        u1.interpolate(flow.w.sub(0).collapse())
        return Q1, p, u1

    def _pressure_offset(self, xyz: np.ndarray, p: np.ndarray) -> float:
        # the monolithic solve removes the mean of p (docs/ibm.md §3): shift so that p = 0 on the top
        comm = self.mesh.comm
        top = np.isclose(xyz[:, 1], self.si.L_y)
        s = comm.allreduce(float(p[top].sum()), op=__import__("mpi4py").MPI.SUM)
        n = comm.allreduce(int(top.sum()), op=__import__("mpi4py").MPI.SUM)
        return s / max(n, 1)

    def write(self, t: float) -> None:
        """A VTX frame in ``fluid/``: u (P2) in u.bp, p and α (P1) in fields.bp."""
        if self.out is None:
            return
        from dolfinx import fem
        from dolfinx.io import VTXWriter

        flow = self.flow
        if self._writers is None:
            folder = self.out / "fluid"
            folder.mkdir(parents=True, exist_ok=True) if self.mesh.comm.rank == 0 else None
            self.mesh.comm.barrier()
            self._u = fem.Function(flow.V, name="u")
            Q1 = fem.functionspace(self.mesh, ("Lagrange", 1))
            self._p = fem.Function(Q1, name="p")
            self._writers = (VTXWriter(self.mesh.comm, folder / "u.bp", [self._u], engine="BP4"),
                             VTXWriter(self.mesh.comm, folder / "fields.bp", [self._p, flow.alpha],
                                       engine="BP4"))
        self._u.interpolate(flow.w.sub(0).collapse())
        self._p.interpolate(flow.w.sub(1).collapse())
        xyz = self._p.function_space.tabulate_dof_coordinates()
        self._p.x.array[:] -= self._pressure_offset(xyz, self._p.x.array)
        for w in self._writers:
            w.write(t)

    def snapshot(self, t_star: float) -> None:
        """p̃ = p − ρg(L_y − y) and u, averaged over z on the P1 nodes (rank 0), for figure 8."""
        Q1, p, u1 = self._p1_fields()
        n_own = Q1.dofmap.index_map.size_local
        xyz = Q1.tabulate_dof_coordinates()
        pv = p.x.array - self._pressure_offset(xyz, p.x.array)
        si = self.si
        pt = pv - si.rho_f * si.g * (si.L_y - xyz[:, 1])
        uv = u1.x.array.reshape(-1, 3)
        comm = self.mesh.comm
        parts = comm.gather((xyz[:n_own], pt[:n_own], uv[:n_own]), root=0)
        if comm.rank != 0:
            return
        xyz = np.concatenate([q[0] for q in parts])
        pt = np.concatenate([q[1] for q in parts])
        uv = np.concatenate([q[2] for q in parts])
        key = np.round(xyz[:, :2] / (0.25 * si.dx)).astype(np.int64)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        cnt = np.bincount(inv)
        xy = np.stack([np.bincount(inv, xyz[:, k]) / cnt for k in range(2)], 1)
        pm = np.bincount(inv, pt) / cnt
        um = np.stack([np.bincount(inv, uv[:, k]) / cnt for k in range(2)], 1)
        del uniq
        self._snapshots.append((t_star, xy, pm, um))

    def plot_snapshots(self, path: Path, profiles, L_i: float, H_i: float) -> Path | None:
        """Figure 8 panels (the layout of the mesoscale demo)."""
        from vansfem.runs.collapse import FluidHalf

        return FluidHalf.plot_snapshots(self, path, profiles, L_i, H_i)

    def close(self) -> None:
        """Close the VTX files."""
        if self._writers is not None:
            for w in self._writers:
                w.close()


def run_ibm_collapse(scene: Scene, out: str | Path | None = None, *, progress: bool = True,
                     cache: bool | str = True, snapshot_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0),
                     fluid_model: str = "ibm", max_steps: int | None = None, warmup_steps: int = 10,
                     log=None) -> dict[str, Any]:
    """Run the reduced collapse of ``scene`` to rest, ``time.end_time`` or ``max_steps`` fluid steps.

    Args:
        scene: the scene (fluid.model "ibm" for IBM/DEM; "A"/"B" with ``fluid_model="vans"``).
        out: output folder (default ``scene.output.folder``).
        progress: a progress line on rank 0.
        cache: the column cache.
        snapshot_times: t√(g/H_i) of the figure-8 snapshots.
        fluid_model: "ibm" or "vans" (VANS/DEM on the same cut column, vansfem.runs.collapse.FluidHalf).
        max_steps: stop after this many fluid steps (status "stopped ...").
        warmup_steps: IBM: at most this many fluid steps with the gate closed before t = 0, stopping
            once the hydrodynamic force on the grains is their buoyancy to 1 % (the fluid starts from
            rest; the first step's DEM sees no buoyancy).
        log: print-like (default: print on rank 0).
    """
    if fluid_model not in ("ibm", "vans"):
        raise ValueError(f"fluid_model = {fluid_model!r} is out of range: allowed 'ibm' or 'vans'")
    if fluid_model == "ibm" and scene.fluid.model != "ibm":
        raise ValueError(f"fluid.model = {scene.fluid.model!r} is out of range for fluid_model='ibm': "
                         "allowed 'ibm'")
    if fluid_model == "vans" and scene.fluid.model not in ("A", "B"):
        raise ValueError(f"fluid.model = {scene.fluid.model!r} is out of range for fluid_model='vans': "
                         "allowed 'A' or 'B'")
    wall0 = time.perf_counter()
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rank, n_ranks = comm.rank, comm.size
    folder, si, log = start_run(scene, out, rank, log)
    setup = prepare_reduced(scene, comm, log, cache)
    sim, geometry = setup.sim, setup.geometry
    t_unit = geometry.time_unit
    if fluid_model == "ibm":
        fluid = IBMHalf(setup, comm, folder)
        log(f"IBM fluid: {fluid.num_dofs} dofs ({fluid.cells[0]} x {fluid.cells[1]} x {fluid.cells[2]} "
            f"cells), dt_f = {si.dt_fluid:.4g} s = {si.dt_fluid / t_unit:.4g} sqrt(H_i/g), "
            f"Lambda = {si.penalty_number:.3g}, N_sub = {fluid.n_sub}, dt_p = {sim.dt:.4g} s")
    else:
        from vansfem.runs.collapse import FluidHalf

        fluid = FluidHalf(setup, comm, folder)
        fluid.num_dofs = fluid.solver.num_dofs
        log(f"VANS fluid: {fluid.num_dofs} dofs, dt_f = {si.dt_fluid:.4g} s, N_sub = {fluid.n_sub}")
        fluid.initialise()
    # the column's own rest state under the fluid: the floor and walls carry the buoyant weight
    weight = float(np.sum(sim.state.mass)) * si.g
    load_check: dict[str, float] = {}
    t_warm = 0.0
    if fluid_model == "ibm":
        n_warm = 0
        loads = []
        for n_warm in range(1, warmup_steps + 1):
            fluid.step()
            # the walls carry the load: the floor, and by friction the back wall and the gate (Janssen)
            wf = sim.wall_forces(mean=True)
            loads.append((-float(sum(f[1] for f in wf.values())), -float(wf["y-"][1])))
            # the fluid starts from rest: step until it carries the buoyancy (Archimedes) to 1 %
            if n_warm >= 4 and abs(float(np.sum(fluid.coupling.force[:, 1])) / fluid.buoyancy() - 1) < 0.01:
                break
        # averaged over the second half of the warm-up: the contacts ring at t_c ~ Δt_f
        walls, floor = np.mean(loads[len(loads) // 2:], axis=0)
        buoy = fluid.buoyancy()
        load_check = {"wall_load": float(walls), "floor_load": float(floor),
                      "buoyant_weight": weight - buoy, "weight": weight,
                      "buoyancy": buoy,
                      "hydro_force_y": float(np.sum(fluid.coupling.force[:, 1]))}
        t_warm = sim.time
        load_check["warmup_steps"] = n_warm
        log(f"at rest after {n_warm} fluid steps, gate closed: the walls carry "
            f"{load_check['wall_load']:.5g} N (floor {load_check['floor_load']:.5g} N) against the "
            "buoyant weight "
            f"{load_check['buoyant_weight']:.5g} N; the fluid pushes the grains up by "
            f"{load_check['hydro_force_y']:.5g} N (buoyancy rho g sum V^alpha = {buoy:.5g} N)")
    sim.remove_wall("gate")

    record_every = 0.05 * t_unit
    frame_every = scene.time.end_time * t_unit / max(scene.output.frames, 1)
    steps_per_record = max(1, round(record_every / si.dt_fluid))
    recorder = (TimeSeriesRecorder(folder / "timeseries.csv", geometry,
                                   extra_columns=("contacts", "hydro_force_y", "wall_s"))
                if rank == 0 else None)
    writer = ParaViewWriter(folder / "paraview", "particles") if rank == 0 else None
    bar = Progress(scene.time.end_time, label=scene.name, enabled=progress and rank == 0)
    rows: list[dict[str, float]] = []
    next_frame = 0.0
    snaps = list(snapshot_times)
    t_output = 0.0

    def hydro_y() -> float:
        if fluid_model == "ibm":
            return float(np.sum(fluid.coupling.force[:, 1]))
        return float("nan")

    def record() -> dict[str, float]:
        nonlocal next_frame, t_output
        t0 = time.perf_counter()
        row = {}
        t_run = sim.time - t_warm
        if rank == 0:
            row = recorder.record_state(t_run, sim.state, step=sim.n_steps, contacts=sim.contacts(),
                                        hydro_force_y=hydro_y(), wall_s=time.perf_counter() - wall0)
        row = comm.bcast(row, root=0)
        rows.append(row)
        if t_run >= next_frame - 1e-12 * t_unit:
            if rank == 0:
                writer.write_state(t_run, sim.state)
            fluid.write(t_run)
            next_frame += frame_every
        while snaps and row["t_star"] >= snaps[0] - 1e-9:
            fluid.snapshot(snaps.pop(0))
        t_output += time.perf_counter() - t0
        return row

    def advance() -> int:
        for _ in range(steps_per_record):
            fluid.step()
        return steps_per_record

    record()
    status, n_fluid = march(advance, record, rows, scene, si, bar, sim, log, max_steps=max_steps)
    bar.close(rows[-1]["t_star"])
    if rank == 0:
        recorder.close()
        writer.write_state(sim.time - t_warm, sim.state)
    series, runout, T95 = collapse_series(rows, si, t_unit)
    wall = time.perf_counter() - wall0
    timings = dict(getattr(fluid, "timings", {}))
    if fluid_model == "vans":
        timings = dict(fluid.coupling.timings)
    timings["output"] = t_output
    fluid.close()
    summary: dict[str, Any] = {
        "scene": scene.name,
        "fluid_model": fluid_model,
        "status": status,
        "runout": runout,
        "T95": T95,
        "n_particles": setup.n_particles,
        "n_ranks": n_ranks,
        "wall_time_s": wall,
        "phi_i_parent": setup.column.phi,
        "phi_i_whole_column": setup.phi_cut,
        "parent_column_length": parent_scene(scene).geometry.column_length,
        "t_end_star": float(series["t_star"][-1]),
        "fluid_steps": n_fluid,
        "n_fluid_dofs": int(fluid.num_dofs),
        "n_sub": setup.n_sub,
        "dt_fluid": si.dt_fluid,
        "dt_dem": sim.dt,
        "k_n": setup.contact.stiffness_normal,
        "code_version": code_version(),
        "timings_s": timings,
        "seconds_per_fluid_step": timings.get("coupled_step", float("nan"))
        / max(n_fluid + load_check.get("warmup_steps", 0), 1),
        "rest_load": load_check,
        "final_positions_sum": float(np.sum(sim.state.x)),
        "si": si.as_dict(),
    }
    log(f"runout (X_f - L_i)/L_i = {runout:.3f}, T95 sqrt(g/H_i) = {T95:.3f} ({status}), "
        f"{wall:.1f} s on {n_ranks} rank(s), {n_fluid} fluid steps")
    if rank == 0:
        geo = scene.geometry
        title = (f"{scene.name} ({fluid_model}): a = {geo.aspect_ratio}, L_i/d = {geo.column_length:g}, "
                 f"L_z/d = {geo.depth:g}, N = {setup.n_particles}")
        profiles = load_profiles(recorder.profile_path)
        plot_collapse(series, geometry, folder / "collapse.png", profiles=profiles, title=title)
        fluid.plot_snapshots(folder / "pressure_snapshots.png", profiles, si.L_i, si.H_i)
        np.save(folder / "final_positions.npy", sim.state.x)
        (folder / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary
