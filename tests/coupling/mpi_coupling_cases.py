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
slabs every 4 fluid steps (`vansfem.coupling.step.REBALANCE_EVERY`) and rebalances them.

Checkpoint and resume of the distributed run: at fluid step ``CHECKPOINT_AT`` the distributed run saves
its state as the collapse driver's checkpoint does (the DEM's, the solver's, the projector's and the
coupling's ``state_dict``, each through an in-memory ``.npz``); a new DEM, mesh, solver, projector and
coupling are built from the initial grains, restored from it and run to the end (``resumed``); and a
control (semi-implicit exchange) is resumed with the lagged fluid velocity at the grains, ũ_i, dropped.
"""

import io
import json
import math
import sys
import time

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
from vansfem.vans.boundary import FreeSlip, NoSlip
from vansfem.vans.closures import DragLaw
from vansfem.vans.solver import VANSSolver

D, RHO_P, RHO_F, ETA, G = 1e-4, 2500.0, 1000.0, 1e-3, 9.81
TAU_P = RHO_P * D**2 / (18 * ETA)          # Stokes relaxation time of a grain, 1.4e-3 s
U = 2.0 * D / TAU_P                         # the throw: about 2 d of travel before the drag stops it
STEPS = 12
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


def build(kind: str, exchange: str, comm: MPI.Comm, perm: np.ndarray | None = None):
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
    tm = box_mesh(comm, (round(lx / D), round(ly / D)), (0.0, 0.0), (lx, ly))
    solver = VANSSolver(tm, [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), NoSlip("top")],
                        rho=RHO_F, eta=ETA, gravity=(0.0, -G), model="A", convection="none",
                        particle_element=("DG", 0))
    proj = Projector(tm.mesh, kernel="gaussian", width=D, spanwise_depth=lz, space="DG0", warn=False,
                     quadrature_degree=1, reuse_tolerance=0.01 * D, distributed=kind == "distributed")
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
        return {k: (f[k].item() if f[k].ndim == 0 and f[k].dtype.kind != "U" else
                    str(f[k]) if f[k].ndim == 0 else f[k]) for k in f.files}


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
        checkpoint: list | None = None) -> dict:
    """A run of STEPS fluid steps; with ``checkpoint`` (a list) the state at CHECKPOINT_AT is appended."""
    sim, solver, proj, cpl, dt_f, order = build(kind, exchange, comm, perm)
    cpl.initialise(steady=True)
    for k in range(STEPS):
        if checkpoint is not None and k == CHECKPOINT_AT:
            checkpoint.append(save(sim, solver, proj, cpl))
        cpl.step(dt_f)
    return result(kind, sim, proj, cpl, order, comm)


def result(kind: str, sim, proj, cpl, order: np.ndarray, comm: MPI.Comm) -> dict:
    led = cpl.ledger
    out = {"fluid_loss": led.fluid_loss[:2].tolist(), "particle_gain": led.particle_gain[:2].tolist(),
           "residual": float(np.abs(led.residual).max() / led.scale)}
    if kind == "distributed":
        g = sim.gather()
        out["x"], out["v"] = g["x"], g["v"]
        st = comm.allgather(sim.stats())
        out["migrated"] = int(sum(s["n_migrated"] for s in st))
        out["visitors"] = comm.allgather(proj.exchange.n_visitors)
        out["owned"] = [s["n_owned"] for s in st]
        out["rebalances"] = cpl.n_rebalances
    else:
        inv = np.argsort(order)
        out["x"], out["v"] = sim.state.x[inv], sim.state.v[inv]
    return out


def compare(a: dict, b: dict) -> dict:
    return {"dx_d": float(np.abs(a["x"] - b["x"]).max() / D),
            "dv": float(np.abs(a["v"] - b["v"]).max() / U),
            "dloss": float(np.abs(np.subtract(a["fluid_loss"], b["fluid_loss"])).max()
                           / np.abs(b["fluid_loss"]).max()),
            "dgain": float(np.abs(np.subtract(a["particle_gain"], b["particle_gain"])).max()
                           / np.abs(b["particle_gain"]).max())}


def main() -> None:
    comm = MPI.COMM_WORLD
    res: dict = {"ranks": comm.size}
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
    if comm.rank == 0:
        print(json.dumps(res))
        sys.stdout.flush()


if __name__ == "__main__":
    main()
