"""A sphere settling through a periodic cube (a simple cubic array in sedimentation), IBM/DEM coupled.

The mean pressure gradient G = −ρ g − (m_p − ρ V^α) g / |Ω| carries the weight of the whole cell, so
the total momentum stays zero and a steady state exists. At steady state the grain's drag −∫ f dV must
equal the drag of the *fixed* array on the same mesh at the same relative superficial velocity,
K_h 6πηa ((1/|Ω|) ∫ u dV − v_p) (Stokes flow is Galilean invariant), K_h from a steady solve; and
K_h against Zick & Homsy (1982) at φ = 0.064 (K = 2.810) measures the discretisation error.

Usage: python tests/ibm/settling_case.py [d/Δx] [steps] [Λ] [penalty|direct]. Prints one JSON line (rank 0).
"""

import json
import sys
import time

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

from dem.contact import ContactModel
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain
from meshes.refined import RegionRefinement, refined_box
from vansfem.ibm.coupling import IBMDEMCoupling
from vansfem.ibm.fluid import IBMFlow
from vansfem.ibm.indicator import InterfaceModel

comm = MPI.COMM_WORLD


def main(d_over_dx: float, n_steps: int, lam: float, forcing: str = "penalty") -> dict:
    L = 1.0
    phi = 0.064
    a = (3 * phi / (4 * np.pi)) ** (1 / 3) * L
    d = 2 * a
    h = d / d_over_dx
    rho, eta, rho_p, g = 1.0, 1.0, 2.56, 1.0
    dt = rho * h**2 / (eta * lam)                     # Λ = ρ h²/(η Δt_f), τ = Δt_f as in (1.3)
    tm = refined_box(comm, [0, 0, 0], [L, L, L], h_coarse=2 * h,
                     refinements=[RegionRefinement((0.5 - a - 2 * h, -1, 0.5 - a - 2 * h),
                                                   (0.5 + a + 2 * h, 2, 0.5 + a + 2 * h), h, 0.5 * a)],
                     periodic=(True, True, True), name="settling")
    grav = np.array([0.0, -g, 0.0])
    model = InterfaceModel.ri(h)
    x0 = np.array([[0.5, 0.6, 0.5]])
    # fixed-array drag on this mesh (the reference of the coupled run)
    fixed = IBMFlow(tm.mesh, rho, eta, model, dt=dt, lower=[0, 0, 0], upper=[L, L, L],
                    periodic=(True, True, True), pressure_gradient=[0.0, 1.0, 0.0], inertia=False,
                    prefix="fix_")
    fixed.set_grains(x0, [a])
    v_alpha = float(fixed.solid_volumes[0])
    m_p = rho_p * 4 / 3 * np.pi * a**3
    G = -rho * grav - (m_p - rho * v_alpha) * grav / L**3
    K_h = slip = None
    if forcing == "penalty":
        # the penalised fixed array is the reference of the penalised coupled run only
        fixed.solve_steady()
        Ff, _ = fixed.hydrodynamic_forces(include_rate=False)
        K_h = Ff[0, 1] / (6 * np.pi * eta * a * fixed.mean_velocity()[1])
        # expected terminal slip of the coupled run, from K_h
        slip = (m_p - rho * v_alpha) * g / (6 * np.pi * eta * a * K_h)
    # forcing="direct": the fractional step with the direct forcing (k = 3, explicit convection); the
    # total momentum then reads ũ for the fluid and the solenoidal u for the rate term (docs/ibm.md §3)
    extra = ({"scheme": "fractional", "forcing": "direct", "forcing_iterations": 3, "convection": "explicit"}
             if forcing == "direct" else {})
    flow = IBMFlow(tm.mesh, rho, eta, model, dt=dt, lower=[0, 0, 0], upper=[L, L, L],
                   periodic=(True, True, True), gravity=grav[:3], pressure_gradient=G, inertia=True,
                   bdf=2, prefix="set_", **extra)
    state = ParticleState.from_arrays(x0.copy(), a, rho_p)
    contact = ContactModel(law="linear", restitution=0.9, friction=0.5, stiffness_normal=1e4)
    # the DEM's cell lists need a period >= 2 (2r + skin): give it a 3L period (a multiple of the
    # fluid's, which wraps positions mod L itself); one grain has no contact anyway
    sim = Simulation(state, contact, Domain.box([0, 0, 0], [3 * L] * 3, periodic=(True, True, True)),
                     gravity=grav)
    cpl = IBMDEMCoupling(flow, sim, substeps=4)
    hist = []
    t0 = time.perf_counter()
    for _ in range(n_steps):
        cpl.step()
        U = flow.mean_velocity()
        vp = sim.state.v[0].copy()
        Ff, _, Iu, _ = flow._grain_integrals()
        drag = -Ff[0]                                 # −∫ f_j dV
        hist.append({"t": cpl.time, "vp": vp[1], "U": U[1], "drag": drag[1], "F": cpl.force[0, 1],
                     "rel": U[1] - vp[1],
                     "P": float(m_p * vp[1] + rho * (U[1] * L**3 - Iu[0, 1]))})
    wall = time.perf_counter() - t0
    last = hist[-1]
    return {"ranks": comm.size, "dofs": flow.num_dofs(), "d_over_dx": d_over_dx, "K_h": K_h,
            "K_zick_homsy": 2.810, "slip_expected": slip, "hist": hist,
            "drag_over_fixed": (None if K_h is None
                                else last["drag"] / (6 * np.pi * eta * a * K_h * last["rel"])),
            "seconds_per_step": wall / n_steps}


if __name__ == "__main__":
    dd = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 30
    lam = float(sys.argv[3]) if len(sys.argv) > 3 else 3.0
    res = main(dd, n, lam, sys.argv[4] if len(sys.argv) > 4 else "penalty")
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
