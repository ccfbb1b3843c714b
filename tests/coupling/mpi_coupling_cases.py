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
"""

import json
import math
import sys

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
STEPS_3D = 6        # the 3D periodic case: 2 s CPU per run at 12 steps, halved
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


def run(kind: str, exchange: str, comm: MPI.Comm, perm: np.ndarray | None = None, dim: int = 2) -> dict:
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
    cpl.initialise(steady=True)
    mass = max(abs(cpl.step(dt_f)["mass_residual"]) for _ in range(STEPS if dim == 2 else STEPS_3D))
    led = cpl.ledger
    out = {"fluid_loss": led.fluid_loss[:2].tolist(), "particle_gain": led.particle_gain[:2].tolist(),
           "residual": float(np.abs(led.residual).max() / led.scale),
           "mass_residual": mass}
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
        dist = run("distributed", exchange, comm)
        shuf = run("shuffled", exchange, comm, perm)
        r = {"distributed": compare(dist, ref), "shuffled": compare(shuf, ref),
             "residual": [ref["residual"], dist["residual"]], "migrated": dist["migrated"],
             "visitors": dist["visitors"], "owned": dist["owned"], "rebalances": dist["rebalances"],
             "travel_d": float(np.abs(ref["x"][:, 0] - cloud()[0][:, 0]).max() / D)}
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
