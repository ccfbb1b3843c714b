"""Grains at rest in stiff contact with the direct forcing: the hydrodynamic force against the buoyancy.

Two cases (docs/ibm.md §3 "Grains at rest"), each printing one JSON line ``RESULT {...}`` (rank 0):

* ``stack``: a vertical stack of n grains on the no-slip floor of a box periodic in x and z of side d (a
  simple cubic column, every grain touching its images' supports), d/Δx = 2, R_o with σ = Δx/2, the fluid and
  grains of the reduced microscale collapse (d = 0.15 mm, ρ_p = 2500, ρ_f = 976.6 kg/m³, η = 8.82·10⁻⁴ Pa s:
  St = 0.5, r = 1.6), its contact law (k_n = 1.17 N/m, e = 0.9) and its step Δt_f = 0.5 Δx/√(g·4d). The
  contacts start at the overlaps that carry the buoyant weight m g − ρ V^α g, so the state at rest is an
  equilibrium: the fluid must carry Σ ρ V_j^α g.
* ``column``: the gate-closed warm-up of `demos/ibm_microscale.py` (84 grains, 71,679 dofs) through the
  runner's `IBMModel`, F_y/B and the walls' load per fluid step.

Usage: ``python tests/ibm/resting_case.py stack '{"rate_velocity": "predicted"}'`` (options as JSON:
n, steps, rate_velocity, k, start = "buoyancy" | "zero") or
``python tests/ibm/resting_case.py column '{"steps": 40}'`` (steps, rate_velocity, pressure_update =
"rotational" | "standard").
"""

import json
import math
import sys
import time

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

comm = MPI.COMM_WORLD

# the reduced microscale scene (demos/ibm_microscale.py at d/Δx = 2; vansfem.runs.scene gives these values)
D, G_ACC, RHO_P, RHO_F, ETA, K_N = 1.5e-4, 9.81, 2500.0, 976.5625, 8.8226e-4, 1.1702


def stack(n: int = 6, steps: int = 20, rate_velocity: str = "solenoidal", k: int = 3,
          start: str = "buoyancy") -> dict:
    from dolfinx import mesh

    from dem.contact import ContactModel
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import Domain
    from vansfem.ibm.coupling import IBMDEMCoupling
    from vansfem.ibm.fluid import IBMFlow
    from vansfem.ibm.indicator import InterfaceModel

    d, g = D, G_ACC
    dx = d / 2.0
    H = (n + 1) * d
    dt = 0.5 * dx / math.sqrt(g * 4 * d)                 # the CFL step of the reduced scene (H_i = 4 d)
    msh = mesh.create_box(comm, [[0, 0, 0], [d, H, d]], [2, 2 * (n + 1), 2], mesh.CellType.tetrahedron)
    msh.topology.create_connectivity(2, 3)
    floor = mesh.locate_entities_boundary(msh, 2, lambda x: np.isclose(x[1], 0.0))
    flow = IBMFlow(msh, RHO_F, ETA, InterfaceModel.ro(0.5 * dx), dt=dt, lower=[0, 0, 0], upper=[d, H, d],
                   periodic=(True, False, True), noslip=floor, gravity=(0, -g, 0), inertia=True, bdf=2,
                   prefix="rest_", scheme="fractional", forcing="direct", forcing_iterations=k,
                   convection="explicit", rate_velocity=rate_velocity)
    a = 0.5 * d
    flow.set_grains(np.array([[0.5 * d, a, 0.5 * d]]), [a])
    m = RHO_P * math.pi / 6 * d**3
    w_b = (m - RHO_F * float(flow.solid_volumes[0])) * g        # buoyant weight of one grain
    # contact i (i = 0: the floor) carries the buoyant weight of the n − i grains above it
    y = np.cumsum([a if i == 0 else d for i in range(n)]) - np.cumsum([(n - i) * w_b / K_N for i in range(n)])
    x0 = np.column_stack([np.full(n, 0.5 * d), y, np.full(n, 0.5 * d)])
    sim = Simulation(ParticleState.from_arrays(x0, a, RHO_P),
                     ContactModel(law="linear", restitution=0.9, friction=0.5, stiffness_normal=K_N),
                     # the DEM's cell lists need a period ≥ 2 (2r + skin): 3 fluid periods (no image contacts)
                     Domain.box([0, 0, 0], [3 * d, 3 * H, 3 * d], periodic=(True, False, True)),
                     gravity=(0, -g, 0))
    cpl = IBMDEMCoupling(flow, sim, substeps=max(1, math.ceil(dt / sim.dt)))
    if start == "zero":
        cpl.force[:] = 0.0          # the first version's start: the first sub-cycle sees no buoyancy
    B = RHO_F * g * float(np.sum(flow.solid_volumes))
    t0 = time.perf_counter()
    ratio = []
    for _ in range(steps):
        cpl.step()
        ratio.append(float(np.sum(cpl.force[:, 1])) / B)
    return {"case": "stack", "n": n, "rate_velocity": rate_velocity, "start": start, "dofs": flow.num_dofs(),
            "dt": dt, "substeps": cpl.substeps, "force_over_buoyancy": ratio,
            "wall_s": time.perf_counter() - t0}


def _packed_volume_ratio(model, setup) -> float:
    """Σ_j V_j^α of the packed column over N × V^α of an isolated grain (the cut column's relaxation uses
    the isolated one, `vansfem.runs.preparation`)."""
    from vansfem.ibm.indicator import InterfaceModel, solid_volume

    si = setup.si
    iso = float(solid_volume(0.5 * si.d, InterfaceModel.named("Ro", si.sigma)))
    return float(np.sum(model.flow.solid_volumes)) / (model.sim.state.n * iso)


def column(steps: int = 40, rate_velocity: str = "solenoidal", resolution: float = 2.0,
           pressure_update: str = "rotational") -> dict:
    from vansfem.runs.fluid_models import IBMModel
    from vansfem.runs.preparation import prepare
    from vansfem.runs.scene import (
        ContactParameters,
        FluidParameters,
        GeometryParameters,
        OutputParameters,
        Scene,
        TimeParameters,
    )

    # the scene of demos/ibm_microscale.py --resolution 2 --forcing direct
    fluid = FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, inertia=True, resolution=resolution,
                            interface="Ro", sigma_over_d=0.5 / resolution, penalty_number=None,
                            scheme="fractional", forcing="direct", forcing_iterations=3)
    scene = Scene(name="rest", fluid=fluid,
                  geometry=GeometryParameters(aspect_ratio=0.5, column_length=8.0, depth=3.0, tank_length=2.0,
                                              tank_height=0.8),
                  contact=ContactParameters(law="linear", max_overlap=1e-3, restitution=0.9, friction=0.5),
                  time=TimeParameters(end_time=16, fluid_step=0.02, rest_energy=1e-5),
                  output=OutputParameters(folder="output/resting_case", frames=4))
    setup = prepare(scene, comm, log=lambda *a: None)
    model = IBMModel(setup, comm, None)
    model.flow.rate_velocity = rate_velocity
    if pressure_update == "standard":
        model.flow._chi = 0.0       # p^{n+1} = p^n + φ (the divergence solve is then skipped)
    sim = model.sim
    weight = float(np.sum(sim.state.mass)) * setup.si.g
    t0 = time.perf_counter()
    ratio, walls, v_mean = [], [], []
    for _ in range(steps):
        model.step()
        v_mean.append(float(np.mean(sim.state.v[:, 1])))       # the grains' mean vertical velocity [m/s]
        B = model.buoyancy()
        ratio.append(float(np.sum(model.coupling.force[:, 1])) / B)
        walls.append(-float(sum(f[1] for f in sim.wall_forces(mean=True).values())) / (weight - B))
    return {"case": "column", "rate_velocity": rate_velocity, "pressure_update": pressure_update,
            "n_grains": int(sim.state.n), "dofs": model.num_dofs, "dt": setup.si.dt_fluid,
            "force_over_buoyancy": ratio, "walls_over_buoyant_weight": walls, "v_mean_y": v_mean,
            "sum_V_alpha_over_isolated": _packed_volume_ratio(model, setup),
            "wall_s": time.perf_counter() - t0}


if __name__ == "__main__":
    case = sys.argv[1] if len(sys.argv) > 1 else "stack"
    kw = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    res = {"stack": stack, "column": column}[case](**kw)
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
