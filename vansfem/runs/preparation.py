"""The column of a collapse run and its DEM: contact law, preparation (or cut), domain with the gate.

A column at least as large as `dem.packing` prepares (`scene.PREPARATION_MINIMUM`) is prepared (or
loaded from the cache) as it is. A smaller one (``scene.geometry.needs_cut``) is **cut** from the
smallest preparable column of the same a, L_z, φ_i, seed and contact law (`parent_scene`): the grains
with x + r > L_i or y + r > H_i are removed (the protocol's own step 3, applied to the length too), and
the cut column relaxes with the gate closed under the buoyant weight before the run (IBM: the buoyancy
of V^α, the volume of the α profile, vansfem.ibm.indicator.solid_volume). The parent's contact
stiffness is kept (its column is taller, so the reduced column is a little stiffer than its own 1e-3 d
rule); φ_i is reported for the parent (measured ≥ 2 d from every boundary) and for the whole cut column
(walls included, so lower). The same preparation serves the dry, VANS and IBM runs.

Rank 0 prepares (or loads) the column and broadcasts it; a failure there is raised on every rank
(`vansfem.runs.failure.collective`), never left to hang the others in the broadcast. On the distributed
DEM (`uses_distributed_dem`: ``dem.distributed = true``, or a VANS scene on more than one rank with the key
omitted) rank 0 alone holds the column (it cuts and relaxes it) and broadcasts only its figures; each rank
receives the grains of its slab from the `dem.parallel.DistributedSimulation`'s construction, and the
driver reads the DEM through `DistributedRunDEM`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dem.contact import ContactModel
from dem.diagnostics import CollapseGeometry
from dem.packing import Column, ColumnSpec, prepare_column
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall
from vansfem.runs.failure import collective, inject_fault
from vansfem.runs.scene import PREPARATION_MINIMUM, GeometryParameters, Scene
from vansfem.runs.si import SIValues

__all__ = ["CollapseSetup", "DistributedRunDEM", "cached_column_path", "column_spec", "contact_model",
           "parent_scene", "prepare", "prepare_column_checked", "uses_distributed_dem"]


def uses_distributed_dem(scene: Scene, n_ranks: int) -> bool:
    """Whether a run of ``scene`` on ``n_ranks`` ranks uses the distributed DEM (``dem.distributed``).

    The key as given; omitted: a VANS scene (fluid.model A or B) on more than one rank (the replicated
    DEM's per-rank grain set is every grain), the replicated DEM otherwise (one rank; the dry and IBM
    scenes, which the distributed DEM does not run).
    """
    if scene.dem.distributed is not None:
        return bool(scene.dem.distributed)
    return n_ranks > 1 and scene.fluid.model in ("A", "B")


class DistributedRunDEM:
    """A `dem.parallel.DistributedSimulation` as the collapse driver reads a serial `Simulation`.

    The driver reads the grains (``state``), the contact count and the elastic energy on rank 0, at its
    records. On the distributed DEM these are a gather and reductions, so :meth:`sync` (collective; the
    fluid model's ``record`` calls it on every rank) takes them: rank 0 then holds every grain (for the
    time series and the output files, not for the time loop), the other ranks their own. Everything else
    is the distributed DEM's (time, n_steps, dt, remove_wall, …). Its :meth:`state_dict` is collective
    (``collective_state``): the driver calls it on every rank; rank 0 gets the whole DEM by global id.

    Attributes:
        dem: the distributed DEM.
    """

    collective_state = True
    """`state_dict` must be called on every rank (the driver's checkpoint)."""

    def __init__(self, dem: Any) -> None:
        self.dem = dem
        self._state: ParticleState | None = None
        self._contacts = 0
        self._e_el = 0.0

    def __getattr__(self, name: str) -> Any:
        if name == "dem":       # not set yet (a copy or an unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.dem, name)

    def sync(self) -> None:
        """Gather the grains on rank 0 (by global id) and reduce the contacts and the elastic energy."""
        from vansfem.coupling.exchange import gather_by_id

        d = self.dem
        mine = {"x": d.owned("x"), "v": d.owned("v"), "omega": d.owned("omega"),
                "radius": d.owned("radius"), "density": d.owned("density")}
        got = gather_by_id(d.comm, d.global_ids, mine)       # rank 0: every grain, by id
        if got is None:
            got = mine
        self._state = ParticleState(got["x"], got["v"], got["omega"], got["radius"], got["density"])
        self._contacts = d.contacts()
        self._e_el = d.elastic_energy()

    @property
    def state(self) -> ParticleState:
        """The grains at the last :meth:`sync` (every grain on rank 0)."""
        if self._state is None:
            self.sync()
        return self._state

    def contacts(self) -> int:
        """Contacts of all ranks at the last :meth:`sync`."""
        return self._contacts

    def elastic_energy(self) -> float:
        """Elastic energy of all ranks at the last :meth:`sync` [J]."""
        return self._e_el

    def state_dict(self) -> dict[str, Any] | None:
        """`DistributedSimulation.state_dict` on rank 0, by global id (collective; None elsewhere)."""
        return self.dem.state_dict()

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Continue the saved run in the distributed DEM (collective; ``d`` is read on rank 0 only).

        On as many ranks as wrote it, the DEM's layout is restored and the run continues bit for bit
        (`DistributedSimulation.from_state_dict`); the other ranks' ``d`` may lack the grain arrays.
        """
        self.dem.load_state_dict(d if self.dem.rank == 0 else None)
        self._state = None


def contact_model(scene: Scene, si: SIValues) -> ContactModel:
    """The contact law of a scene: k_n from the overlap under the column's (buoyant) weight.

    A contact carrying the weight of the column over one grain's footprint, F = Δρ φ_i g H_i d², overlaps
    by max_overlap·d: k_n = Δρ φ_i g H_i d / max_overlap (Δρ = ρ_p − ρ_f, ρ_p when dry).
    """
    c, p = scene.contact, scene.particles
    if c.law == "hertz":
        raise ValueError("contact.law = 'hertz' is not supported by scenes yet: allowed 'linear'")
    k_n = (si.rho_p - si.rho_f) * p.solid_fraction * si.g * si.H_i * si.d / c.max_overlap
    return ContactModel(law="linear", stiffness_normal=k_n, restitution=c.restitution, friction=c.friction)


def parent_scene(scene: Scene) -> Scene:
    """The smallest column `dem.packing` prepares with the scene's a, L_z, φ_i and seed (itself if large)."""
    g = scene.geometry
    if not g.needs_cut:
        return scene
    length = max(g.column_length, PREPARATION_MINIMUM[0], PREPARATION_MINIMUM[1] / g.aspect_ratio)
    geo = GeometryParameters(aspect_ratio=g.aspect_ratio, column_length=length, depth=g.depth,
                             tank_length=g.tank_length, tank_height=g.tank_height)
    # the same fluid step in seconds (time.fluid_step is in √(H_i/g), and H_i differs)
    time_ = dataclasses.replace(scene.time, fluid_step=scene.time.fluid_step
                                * math.sqrt(g.aspect_ratio * g.column_length / (g.aspect_ratio * length)))
    return dataclasses.replace(scene, geometry=geo, time=time_)


@dataclass
class CollapseSetup:
    """The prepared pieces of a collapse run.

    Attributes:
        scene: the scene run.
        si: its SI values.
        contact: the contact law (the parent's when cut).
        column: the prepared column (the parent when cut).
        sim: the DEM, gate closed.
        geometry: the scales of the diagnostics.
        n_sub: DEM steps per fluid step (1 for a dry scene).
        cut: whether the column was cut from ``column``.
        n_particles: grains in the run.
        distributed: whether ``sim`` is the distributed DEM (`uses_distributed_dem`).
        phi_whole_column: solid fraction of the whole run column (walls included) [-].
        parent_length: L_i/d of the prepared column.
    """

    scene: Scene
    si: SIValues
    contact: ContactModel
    column: Column
    sim: Simulation
    geometry: CollapseGeometry
    n_sub: int = 1
    cut: bool = False
    n_particles: int = 0
    phi_whole_column: float = float("nan")
    parent_length: float = float("nan")
    distributed: bool = False


def column_spec(scene: Scene) -> tuple[ColumnSpec, ContactModel]:
    """The column `dem.packing` prepares for ``scene`` (its `parent_scene`) and the contact law."""
    si = scene.si()
    parent = parent_scene(scene)
    contact = contact_model(parent, parent.si())
    p, g = parent.particles, parent.geometry
    spec = ColumnSpec(aspect_ratio=g.aspect_ratio, length=g.column_length, depth=g.depth,
                      phi=p.solid_fraction, diameter=p.diameter, density=p.density,
                      polydispersity=p.polydispersity, seed=p.seed,
                      gravity=si.g * (1.0 - si.rho_f / si.rho_p))
    return spec, contact


def cached_column_path(spec: ColumnSpec, contact: ContactModel, cache: bool | str | Path = True) -> Path:
    """The file `dem.packing.prepare_column` caches this column in (``cache`` as there, not False)."""
    from dem.packing import DEFAULT_OPTIONS, _cache_key, cache_folder

    folder = cache_folder() if cache is True else Path(cache)
    return folder / f"column_{_cache_key(spec, contact, dict(DEFAULT_OPTIONS))}.npz"


def prepare_column_checked(spec: ColumnSpec, contact: ContactModel, cache: bool | str | Path,
                           log=print) -> Column:
    """`dem.packing.prepare_column`, rebuilding (with a note) a cached column that cannot be read.

    A cache file that is truncated or corrupted (e.g. a bare ``zipfile.BadZipFile``) is removed and the
    column prepared again, which rewrites the cache.
    """
    if cache:
        path = cached_column_path(spec, contact, cache)
        if path.exists():
            try:
                Column.load(path)
            except Exception as err:  # noqa: BLE001 — any unreadable cache file is rebuilt
                log(f"note: the cached column {path} cannot be read ({type(err).__name__}: {err}); "
                    "it is removed and the column prepared again")
                path.unlink()
    return prepare_column(spec, contact, cache=cache, progress=log)


def _ibm_relax_gravity(scene: Scene, si: SIValues) -> float:
    # the IBM buoyancy acts on V^α, not on the sphere (R_o: more, R_i: less, docs/ibm.md §1): the cut
    # column relaxes under the weight it will carry in the run
    from vansfem.ibm.indicator import InterfaceModel, solid_volume

    ratio = float(solid_volume(0.5 * si.d, InterfaceModel.named(scene.fluid.interface, si.sigma))
                  / (np.pi / 6.0 * si.d**3))
    return si.g * (1.0 - ratio * si.rho_f / si.rho_p)


def _no_grains() -> ParticleState:
    """An empty state: the grains of a rank that does not hold the column (the distributed DEM)."""
    z3 = np.zeros((0, 3))
    return ParticleState(z3, z3.copy(), z3.copy(), np.zeros(0), np.zeros(0))


def prepare(scene: Scene, comm: Any = None, log=print, cache: bool | str = True,
            relax_time: float = 1.0) -> CollapseSetup:
    """The column (cut from `parent_scene` when needed), the DEM with the gate closed, its sub-step.

    Args:
        scene: the scene.
        comm: MPI communicator (rank 0 prepares, then broadcasts the column, or on the distributed DEM
            only its figures: there the other ranks get their grains from the DEM) or None.
        log: print-like.
        cache: the column cache of `dem.packing.prepare_column`.
        relax_time: t√(g/H_i) of relaxation of a cut column, gate closed, under the buoyant weight.
    """
    si = scene.si()
    spec, contact = column_spec(scene)
    g = parent_scene(scene).geometry
    g_buoyant = spec.gravity
    rank = 0 if comm is None else comm.rank
    size = 1 if comm is None else comm.size
    distributed = uses_distributed_dem(scene, size)
    # the distributed DEM on several ranks: rank 0 alone holds the column, cuts and relaxes it; the other
    # ranks get its figures, and their grains from the DistributedSimulation (no rank but 0 holds them all)
    alone = distributed and size > 1
    column = None
    with collective(comm, "column preparation"):
        if rank == 0:
            inject_fault("column", rank)
            column = prepare_column_checked(spec, contact, cache, log)
    if alone:
        light = comm.bcast(None if rank else dataclasses.replace(column, state=_no_grains()), root=0)
        column = column if rank == 0 else light
    elif size > 1:
        column = comm.bcast(column, root=0)
    L_i, H_i = si.L_i, si.H_i
    gate = PlaneWall(name="gate", point=np.array([L_i, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]))

    def domain() -> Domain:
        return Domain.box([0.0, 0.0, 0.0], [si.L_x, si.L_y, si.L_z], periodic=(False, False, True),
                          extra_walls=(dataclasses.replace(gate),))

    cut = scene.geometry.needs_cut
    state, sim, n_sub = _no_grains(), None, 1
    # rank 0 alone: a failure there (a refused contact law, an unstable relaxation) reaches every rank
    with collective(comm, "preparation") if alone else contextlib.nullcontext():
        if not alone or rank == 0:
            x, r, rho = column.state.x, column.state.radius, column.state.density
            keep = (x[:, 0] + r <= L_i) & (x[:, 1] + r <= H_i) if cut else np.ones(r.shape, bool)
            state = ParticleState.from_arrays(x[keep], r[keep], np.broadcast_to(rho, r.shape)[keep])
            if cut:
                # the cut unloads the contacts near the new faces: let the column find its rest under the
                # buoyant weight (the run's DEM carries the full weight, the fluid the buoyancy)
                g_relax = _ibm_relax_gravity(scene, si) if scene.fluid.model == "ibm" else g_buoyant
                relax = Simulation(state, contact, domain(), gravity=(0.0, -g_relax, 0.0),
                                   dt_safety=scene.contact.dt_safety)
                relax.step(max(1, math.ceil(relax_time * si.time_unit / relax.dt)))
                state = ParticleState.from_arrays(relax.state.x, relax.state.radius, relax.state.density)
            sim = Simulation(state, contact, domain(), gravity=(0.0, -si.g, 0.0),
                             dt_safety=scene.contact.dt_safety)
            if scene.fluid.enabled:
                # the DEM step t_c/dt_safety, shortened so that N_sub steps fill one fluid step exactly
                n_sub = max(1, math.ceil(si.dt_fluid / sim.dt - 1e-9))
                sim.dt = si.dt_fluid / n_sub
    # the figures of the grains (rank 0's when it alone holds them)
    figures = (sim.dt if sim is not None else 0.0, n_sub, int(state.n),
               float(np.sum(4.0 / 3.0 * np.pi * state.radius**3)))
    if alone:
        figures = comm.bcast(figures, root=0)
    dt_p, n_sub, n_grains, volume = figures
    if distributed:
        # each rank keeps the grains of its slab (balanced by count), sent by rank 0 when it alone holds
        # them, else taken from the broadcast column
        from mpi4py import MPI

        from dem.parallel import DistributedSimulation

        # rank 0 alone: its grains are 0 … N − 1, the others hold none (their state is empty)
        ids = np.arange(state.n, dtype=np.int64) if alone else None
        dist = DistributedSimulation(state, contact, domain(), comm=MPI.COMM_WORLD if comm is None else comm,
                                     global_ids=ids, gravity=(0.0, -si.g, 0.0), dt=dt_p,
                                     dt_safety=scene.contact.dt_safety)
        sim = DistributedRunDEM(dist)
    geometry = CollapseGeometry(L_i=L_i, H_i=H_i, d=si.d, g=si.g, L_x=si.L_x, L_z=si.L_z)
    phi_whole = volume / (L_i * H_i * si.L_z)
    if cut:
        log(f"column: N = {n_grains} (cut from the prepared L_i/d = {g.column_length:g}, N = "
            f"{column.n_particles}, phi_i = {column.phi:.4f}), whole-column phi = {phi_whole:.4f}")
    else:
        log(f"column: N = {column.n_particles}, phi_i = {column.phi:.4f}, Z = {column.coordination:.2f}")
    return CollapseSetup(scene, si, contact, column, sim, geometry, n_sub, cut=cut, n_particles=n_grains,
                         phi_whole_column=phi_whole, parent_length=float(g.column_length),
                         distributed=distributed)
