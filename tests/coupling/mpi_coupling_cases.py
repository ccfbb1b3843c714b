"""The VANS/DEM coupling on the distributed DEM against the replicated one (run by test_coupling_mpi.py).

``mpiexec -n 2 python tests/coupling/mpi_coupling_cases.py`` prints one JSON line (rank 0). The scene: a
cloud of grains (a lattice at φ = 0.3) thrown along x at U over a floor, settling in a viscous fluid in the
2D spanwise-averaged VANS, so that grains cross the slab bound of the DEM (migrations) and the slab bound
is not where DOLFINx cuts the mesh (the grains are routed to the mesh ranks). Runs, each ``STEPS`` fluid
steps on the same 2-rank mesh:

- ``replicated``: every rank holds every grain (`dem.simulation.Simulation`, the reference);
- ``distributed``: `dem.parallel.DistributedSimulation` with ``Projector(distributed=True)``;
- ``shuffled``: the replicated run with the grains given in another order: the same physics summed in
  another order, whose difference from ``replicated`` is the round-off sensitivity δ_order;
- ``serial``: the replicated run on one rank (its own mesh on COMM_SELF, rank 0): another mesh partition;

each for ``exchange = "semi-implicit"`` and ``"implicit"``. The distributed run checks the balance of its
slabs every 4 fluid steps (`vansfem.coupling.step.REBALANCE_EVERY`) and rebalances them. Under
``"3d_periodic"`` the replicated cloud in the 3D VANS periodic in z (`VANSSolver(periodic=...)`, as the
DEM; tests/coupling/test_vans_3d_periodic.py): on 2 ranks, with shuffled grains, and on 1 rank.

The closure laws' UFL path is checked on the same ranks (`closure_cases`).
``python tests/coupling/mpi_coupling_cases.py WORK`` also runs two scenes through the collapse driver on
these ranks, a few fluid steps each, in WORK (`driver_cases`): the 2-rank cases of the admitted-scene
property test (tests/runs/test_scene_admitted.py) and of the extremes map (tests/runs/extreme_map.py).

Checkpoint and resume of the distributed run: at fluid step ``CHECKPOINT_AT`` the distributed run saves
its state as the collapse driver's checkpoint does (the DEM's, the solver's, the projector's and the
coupling's ``state_dict``, each through an in-memory ``.npz``); a new DEM, mesh, solver, projector and
coupling are built from the initial grains, restored from it and run to the end (``resumed``); and a
control (semi-implicit exchange) is resumed with the lagged fluid velocity at the grains, ũ_i, dropped.
"""

import dataclasses
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

import vansfem.coupling.step as coupling_step
from dem.contact import ContactModel
from dem.parallel import DistributedSimulation
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain
from meshes.box import box_mesh
from vansfem.coupling.projection import Projector
from vansfem.coupling.step import VANSDEMCoupling
from vansfem.runs.checkpoint import _value
from vansfem.vans.boundary import FreeSlip, NoSlip
from vansfem.vans.closures import DragLaw
from vansfem.vans.solver import VANSSolver

D, RHO_P, RHO_F, ETA, G = 1e-4, 2500.0, 1000.0, 1e-3, 9.81
TAU_P = RHO_P * D**2 / (18 * ETA)          # Stokes relaxation time of a grain, 1.4e-3 s
U = 2.0 * D / TAU_P                         # the throw: about 2 d of travel before the drag stops it
STEPS = 12
STEPS_3D = 6        # the 3D periodic case: 2 s CPU per run at 12 steps, halved
CHECKPOINT_AT = 9        # after the rebalancing of step 8, before that of step 12
# the balance of the slabs is checked every 4 fluid steps instead of 20 (the cloud drifts into one slab,
# so the rebalancing, with the carried arrays, happens within the 12 steps)
coupling_step.REBALANCE_EVERY = 4


def cloud(nx: int = 12, ny: int = 5, nz: int = 2, phi: float = 0.3):
    s = D * (math.pi / (6 * phi)) ** (1 / 3)
    ix, iy, iz = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    rng = np.random.default_rng(3)
    x = np.column_stack([(ix.ravel() + 0.5) * s + 4 * D, (iy.ravel() + 0.5) * s + 0.6 * D,
                         (iz.ravel() + 0.5) * s]) + rng.uniform(-0.05, 0.05, (ix.size, 3)) * D
    return x, (nx * s + 10 * D, ny * s + 8 * D, nz * s)


def build(kind: str, exchange: str, comm: MPI.Comm, perm: np.ndarray | None = None, dim: int = 2):
    """The DEM, solver, projector and coupling of a run (not initialised), the fluid step, the grain order."""
    x, (lx, ly, lz) = cloud()
    n = x.shape[0]
    order = np.arange(n) if perm is None else perm
    state = ParticleState.from_arrays(x[order], np.full(n, D / 2), np.full(n, RHO_P))
    state.v[:, 0] = U
    domain = Domain.box([0.0, 0.0, 0.0], [lx, ly, lz], periodic=(False, False, True))
    contact = ContactModel(stiffness_normal=1.0, restitution=0.5, friction=0.3)
    dt_f = 0.2 * TAU_P
    if kind == "distributed":
        bounds = np.array([0.0, 0.5 * lx + 0.3 * D, lx]) if comm.size == 2 else None
        sim = DistributedSimulation(state, contact, domain, comm=comm, gravity=(0.0, -G, 0.0), bounds=bounds)
    else:
        sim = Simulation(state, contact, domain, gravity=(0.0, -G, 0.0))
    n_sub = max(1, math.ceil(dt_f / sim.dt))
    sim.dt = dt_f / n_sub
    walls = [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), NoSlip("top")]
    if dim == 2:
        tm = box_mesh(comm, (round(lx / D), round(ly / D)), (0.0, 0.0), (lx, ly))
        solver = VANSSolver(tm, walls, rho=RHO_F, eta=ETA, gravity=(0.0, -G), model="A", convection="none",
                            particle_element=("DG", 0))
        periodic = {"spanwise_depth": lz}
    else:
        # cells of 2 d (two across the periodic depth): a few thousand dofs, the coupling's 3D path
        tm = box_mesh(comm, (round(lx / (2 * D)), round(ly / (2 * D)), 2), (0.0, 0.0, 0.0), (lx, ly, lz))
        solver = VANSSolver(tm, walls, rho=RHO_F, eta=ETA, gravity=(0.0, -G, 0.0), model="A",
                            convection="none", particle_element=("DG", 0), periodic=(False, False, True))
        periodic = {"periodic_lengths": (None, None, lz)}
    proj = Projector(tm.mesh, kernel="gaussian", width=D, space="DG0", warn=False, quadrature_degree=1,
                     reuse_tolerance=0.01 * D, distributed=kind == "distributed", **periodic)
    cpl = VANSDEMCoupling(sim, solver, proj, DragLaw("lacaze", xi=1.0), rho_f=RHO_F, eta=ETA, n_sub=n_sub,
                          exchange=exchange)
    return sim, solver, proj, cpl, dt_f, order


def _npz(d: dict | None) -> dict | None:
    """``d`` through an in-memory .npz (what a checkpoint file stores), as `read_checkpoint` gives it."""
    if d is None:
        return None
    buf = io.BytesIO()
    np.savez(buf, **d)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as f:
        return {k: _value(f[k]) for k in f.files}


def save(sim, solver, proj, cpl) -> dict:
    """The distributed run's checkpoint on this rank (the DEM's and the coupling's grains on rank 0)."""
    return {"dem": _npz(sim.state_dict()), "solver": _npz(solver.state_dict()),
            "projector": _npz(proj.state_dict()), "coupling": _npz(cpl.state_dict())}


def resume(exchange: str, comm: MPI.Comm, ck: dict, drop_u_tilde: bool = False) -> dict:
    """A new distributed run restored from ``ck``, run from CHECKPOINT_AT to STEPS."""
    sim, solver, proj, cpl, dt_f, order = build("distributed", exchange, comm)
    sim.load_state_dict(ck["dem"])
    solver.load_state_dict(ck["solver"])
    proj.load_state_dict(ck["projector"])
    coupling = dict(ck["coupling"])
    if drop_u_tilde and "u_tilde" in coupling:
        coupling["u_tilde"] = np.zeros_like(coupling["u_tilde"])
    cpl.load_state_dict(coupling)
    for _ in range(CHECKPOINT_AT, STEPS):
        cpl.step(dt_f)
    out = result("distributed", sim, proj, cpl, order, comm)
    out["restored_exactly"] = sim.restored_exactly
    return out


def run(kind: str, exchange: str, comm: MPI.Comm, perm: np.ndarray | None = None,
        checkpoint: list | None = None, dim: int = 2) -> dict:
    """A run of STEPS fluid steps (STEPS_3D in 3D); with ``checkpoint`` (a list) the state at CHECKPOINT_AT
    is appended."""
    sim, solver, proj, cpl, dt_f, order = build(kind, exchange, comm, perm, dim)
    cpl.initialise(steady=True)
    impulse = np.zeros(3)         # Σ_steps Δt_f Σ_i F_i of the per-grain force `hydro_force`
    mass = 0.0
    for k in range(STEPS if dim == 2 else STEPS_3D):
        if checkpoint is not None and k == CHECKPOINT_AT:
            checkpoint.append(save(sim, solver, proj, cpl))
        mass = max(mass, abs(cpl.step(dt_f)["mass_residual"]))
        impulse += dt_f * cpl._gsum(cpl.hydro_force())
    out = result(kind, sim, proj, cpl, order, comm, impulse)
    out["mass_residual"] = mass
    return out


def result(kind: str, sim, proj, cpl, order: np.ndarray, comm: MPI.Comm,
           impulse: np.ndarray | None = None) -> dict:
    led = cpl.ledger
    out = {"fluid_loss": led.fluid_loss[:2].tolist(), "particle_gain": led.particle_gain[:2].tolist(),
           "residual": float(np.abs(led.residual).max() / led.scale)}
    if impulse is not None:     # the grains' side of the ledger: the drag gain and the pressure impulse given
        out["force_vs_ledger"] = float(np.abs(impulse - led.particle_gain - led.pressure_particles)[:2].max()
                                       / np.abs(led.particle_gain + led.pressure_particles)[:2].max())
    F = cpl.hydro_force()
    if kind == "distributed":
        g = sim.gather()
        out["x"], out["v"] = g["x"], g["v"]
        st = comm.allgather(sim.stats())
        out["migrated"] = int(sum(s["n_migrated"] for s in st))
        out["visitors"] = comm.allgather(proj.exchange.n_visitors)
        out["owned"] = [s["n_owned"] for s in st]
        out["rebalances"] = cpl.n_rebalances
        parts = comm.allgather((sim.global_ids, F))          # the per-grain force, by global id
        ids = np.concatenate([q[0] for q in parts])
        out["F"] = np.concatenate([q[1] for q in parts])[np.argsort(ids)]
    else:
        inv = np.argsort(order)
        out["x"], out["v"], out["F"] = sim.state.x[inv], sim.state.v[inv], F[inv]
    return out


def compare(a: dict, b: dict) -> dict:
    return {"dx_d": float(np.abs(a["x"] - b["x"]).max() / D),
            "dv": float(np.abs(a["v"] - b["v"]).max() / U),
            "dF": float(np.abs(a["F"] - b["F"]).max() / np.abs(b["F"]).max()),
            "dloss": float(np.abs(np.subtract(a["fluid_loss"], b["fluid_loss"])).max()
                           / np.abs(b["fluid_loss"]).max()),
            "dgain": float(np.abs(np.subtract(a["particle_gain"], b["particle_gain"])).max()
                           / np.abs(b["particle_gain"]).max())}


def closure_cases(comm: MPI.Comm) -> dict:
    """The closure laws' UFL path on a mesh shared by the ranks against their numpy path, cell by cell.

    φ and the slip |w| are DG0 fields varying over a 6 × 6 unit square (φ from 0.05 to 0.6, the slip over
    three decades, so that Gidaspow's Ergun and Wen–Yu branches and the laws' Re_p dependence all occur);
    ∫ law(φ, |w|) dx assembled over the ranks against Σ over the owned cells of the numpy value × area,
    summed over the ranks. Returns the largest relative difference per law.
    """
    import ufl
    from dolfinx import fem, mesh

    from vansfem.vans import closures as C

    msh = mesh.create_unit_square(comm, 6, 6)
    Q = fem.functionspace(msh, ("DG", 0))
    n_own = Q.dofmap.index_map.size_local
    xc = Q.tabulate_dof_coordinates()
    phi, slip = fem.Function(Q), fem.Function(Q)
    phi.x.array[:] = 0.05 + 0.55 * xc[:, 0]
    slip.x.array[:] = 10.0 ** (-3.0 + 3.0 * xc[:, 1])
    eta, d, rho = 1e-3, 2e-4, 1000.0
    laws = {"lacaze xi=3": C.drag_law("lacaze", xi=3.0), "di felice": C.drag_law("di-felice"),
            "beetstra": C.drag_law("beetstra"), "gidaspow": C.drag_law("gidaspow")}
    area = 1.0 / 72.0                       # the triangles of a 6 × 6 unit square
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", C.ClosureRangeWarning)
        for name, law in laws.items():
            sym = law(phi, eta, d, rho_f=rho, slip=slip) if law.needs_slip else law(phi, eta, d)
            num = (law(phi.x.array[:n_own], eta, d, rho_f=rho, slip=slip.x.array[:n_own]) if law.needs_slip
                   else law(phi.x.array[:n_own], eta, d))
            out[name] = (sym, num)
        for name, law in {"series order 3": C.viscosity_law("series", order=3),
                          "krieger-dougherty": C.viscosity_law("krieger-dougherty", phi_max=0.64),
                          "eilers": C.viscosity_law("eilers", phi_max=0.64)}.items():
            out[name] = (law(phi), law(phi.x.array[:n_own]))
        res = {}
        for name, (sym, num) in out.items():
            got = comm.allreduce(fem.assemble_scalar(fem.form(sym * ufl.dx)), op=MPI.SUM)
            want = comm.allreduce(float(np.sum(num)) * area, op=MPI.SUM)
            res[name] = abs(got - want) / abs(want)
    return res


def driver_cases(comm: MPI.Comm, work: Path) -> dict:
    """Two scenes through the collapse driver on ``comm`` (rank 0 reads the results back).

    - ``admitted``: the VANS scene the 1-rank property test draws (`draw_admitted`, seed 5, quick size),
      on the distributed DEM, 1 fluid step: it must start running (no failure, no instability), and the
      per-grain forces it writes (gathered by id) must hold every grain once, with Archimedes' force at the
      release grain by grain (grains and fluid at rest: F_i = ρ_f g V_i e_y, model A's −V_i (∇p)~_i);
    - ``extreme``: the extremes map's point St = 10⁻³ (model B, implicit exchange), one record (5 fluid
      steps): the map's criteria for "stable" (not unstable, finite X_f, Y_g, E_k, E_k ≤ E_p⁰) over it.
    """
    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here.parent / "runs"))
    import extreme_map
    from test_scene_admitted import draw_admitted

    import vansfem.runs.driver as driver
    from dem.diagnostics import load_timeseries
    from vansfem.runs.outputs import read_hydro_forces
    from vansfem.runs.scene import OutputParameters

    # the run's closing figures are not what is tested (and most of a few steps' time)
    driver.collapse_figure = driver.pressure_snapshots_figure = lambda *a, **k: None
    quiet = lambda *a, **k: None  # noqa: E731
    scene = draw_admitted(np.random.default_rng(5), quick=True, model="A")
    scene = dataclasses.replace(scene, dem=dataclasses.replace(scene.dem, distributed=True),
                                output=OutputParameters(frames=1))
    points = dict(extreme_map.points())
    extreme = extreme_map.build(points["St = 0.001 (B, implicit)"])
    extreme = dataclasses.replace(extreme, output=OutputParameters(frames=1))
    res: dict = {}
    for name, sc, steps in (("admitted", scene, 1), ("extreme", extreme, 1)):
        folder = work / name
        s = driver.run(sc, folder, progress=False, log=quiet, max_steps=steps, snapshot_times=())
        if comm.rank != 0:
            continue
        ts = load_timeseries(folder / "timeseries.csv")
        r = {"status": s["status"], "n_ranks": s["n_ranks"], "n_particles": s["n_particles"],
             "finite": bool(all(np.all(np.isfinite(ts[k])) for k in ("X_f", "Y_g", "ek_star"))),
             "ek_max": float(np.max(ts["ek_star"])), "records": int(ts["t_star"].size)}
        forces = read_hydro_forces(folder)
        si = s["si"]
        archimedes = si["rho_f"] * si["g"] * 4.0 / 3.0 * np.pi * forces.radius**3
        r.update(ids_complete=bool(np.array_equal(forces.ids, np.arange(s["n_particles"]))),
                 force_records=int(forces.t_star.size), forces_finite=bool(np.all(np.isfinite(forces.F))),
                 archimedes_y=float(np.abs(forces.F[0, :, 1] / archimedes - 1.0).max()),
                 archimedes_xz=float(np.abs(forces.F[0][:, [0, 2]]).max() / archimedes.min()),
                 distributed=sc.dem.distributed)
        res[name] = r
    return res


def main() -> None:
    comm = MPI.COMM_WORLD
    res: dict = {"ranks": comm.size}
    res["closures"] = closure_cases(comm)
    if len(sys.argv) > 1:
        res["driver"] = driver_cases(comm, Path(sys.argv[1]))
    n = cloud()[0].shape[0]
    perm = np.random.default_rng(7).permutation(n)
    for exchange in ("semi-implicit", "implicit"):
        ref = run("replicated", exchange, comm)
        ck: list = []
        dist = run("distributed", exchange, comm, checkpoint=ck)
        shuf = run("shuffled", exchange, comm, perm)
        t0 = time.perf_counter()
        back = resume(exchange, comm, ck[0])
        t_resume = time.perf_counter() - t0
        r = {"distributed": compare(dist, ref), "shuffled": compare(shuf, ref),
             "resumed": compare(back, dist), "t_resume_s": t_resume,
             "restored_exactly": back["restored_exactly"],
             "resumed_equal": bool(np.array_equal(back["x"], dist["x"])
                                   and np.array_equal(back["v"], dist["v"])),
             "residual": [ref["residual"], dist["residual"]], "migrated": dist["migrated"],
             "force_vs_ledger": [ref["force_vs_ledger"], dist["force_vs_ledger"]],
             "visitors": dist["visitors"], "owned": dist["owned"], "rebalances": dist["rebalances"],
             "travel_d": float(np.abs(ref["x"][:, 0] - cloud()[0][:, 0]).max() / D)}
        if exchange == "semi-implicit":
            r["resumed_without_u_tilde"] = compare(resume(exchange, comm, ck[0], drop_u_tilde=True), dist)
        if comm.size > 1 and exchange == "semi-implicit":
            one = run("replicated", exchange, MPI.COMM_SELF) if comm.rank == 0 else None
            if comm.rank == 0:
                r["distributed_vs_1_rank"] = compare(dist, one)
                r["replicated_vs_1_rank"] = compare(ref, one)
        res[exchange] = r
    ref = run("replicated", "semi-implicit", comm, dim=3)
    shuf = run("shuffled", "semi-implicit", comm, perm, dim=3)
    one = run("replicated", "semi-implicit", MPI.COMM_SELF, dim=3) if comm.rank == 0 else None
    if comm.rank == 0:
        res["3d_periodic"] = {"shuffled": compare(shuf, ref), "vs_1_rank": compare(ref, one),
                              "residual": [ref["residual"], one["residual"]],
                              "mass_residual": [ref["mass_residual"], one["mass_residual"]],
                              "travel_d": float(np.abs(ref["x"][:, 0] - cloud()[0][:, 0]).max() / D)}
    if comm.rank == 0:
        print(json.dumps(res))
        sys.stdout.flush()


if __name__ == "__main__":
    main()
