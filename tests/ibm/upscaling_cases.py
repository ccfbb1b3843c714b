"""Upscaling cases run on 1 or 2 ranks by test_upscaling_arrays.py; prints one JSON line (rank 0).

- couette: plane Couette flow (periodic x and z, walls at y = 0 and 1, no grains) through IBMFlow and
  `samples_from_flow`: (3.5a) gives S_xy = η du/dy, and (3.7) η_eff = η once the Reynolds stress of the
  window (−ρ⟨u'u'⟩, a normal stress) is negligible (ρ = 10⁻¹⁰; with ρ = 1 it shifts η_eff by 4·10⁻⁴).
- shear: a torque-free sphere in a Couette cell (R_o, d/Δx = 3, φ = 0.1): the torque after the linear
  correction of ω, the symmetry of the particle stress that torque-freeness implies.
- array: a small fixed random array (R_o, d/Δx = 3, L = 2.25 d, φ ≈ 0.18): the nodal samples against
  IBMFlow's own grain forces and integrals, the force balance, and local averages for 1-vs-2 ranks.
"""

import json
import sys

import dolfinx_solver  # noqa: F401
import numpy as np
from dolfinx import mesh
from mpi4py import MPI

from vansfem.ibm import upscaling as up
from vansfem.ibm.fluid import IBMFlow
from vansfem.ibm.indicator import InterfaceModel
from vansfem.ibm.validation import random_array, sheared_sphere

comm = MPI.COMM_WORLD
EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


def shear():
    r = sheared_sphere(0.1, 3.0, "Ro")
    s = up.samples_from_flow(r.flow)
    L = r.box
    cell = up.stress_averages(s, np.array([[L / 2, L / 2]]), std=1e6)
    return {"torque_residual": r.torque_residual, "omega": r.omega, "force": float(np.abs(r.force).max()),
            "Sp_xy": float(cell.S_p[0, 0, 1]), "Sp_yx": float(cell.S_p[0, 1, 0]),
            "eta_cell": float(up.effective_viscosity(cell.S, cell.grad_u)[0]), "phi": r.phi}


def couette(rho):
    n, eta = 4, 0.7
    msh = mesh.create_box(comm, [[0, 0, 0], [1, 1, 1]], [n, n, n], mesh.CellType.tetrahedron)
    bottom = mesh.locate_entities_boundary(msh, 2, lambda x: np.isclose(x[1], 0.0))
    top = mesh.locate_entities_boundary(msh, 2, lambda x: np.isclose(x[1], 1.0))
    fl = IBMFlow(msh, rho, eta, InterfaceModel.ro(0.1), dt=1.0, lower=[0, 0, 0], upper=[1, 1, 1],
                 periodic=(True, False, True), noslip=bottom, velocity_bcs=[(top, (1.0, 0.0, 0.0))],
                 inertia=False, prefix="cou_")
    # no set_grains: α = 0 (IBMFlow does not accept an empty grain list)
    fl.solve_steady()
    s = up.samples_from_flow(fl)
    av = up.stress_averages(s, np.array([[0.5, 0.5], [0.3, 0.6]]), std=0.2, period=None)
    return {"eta": eta, "eta_eff": up.effective_viscosity(av.S, av.grad_u).tolist(),
            "dudy": av.grad_u[:, 0, 1].tolist(), "S_xy": av.S[:, 0, 1].tolist()}


def array():
    run = random_array(0.2, 3.0, 2.25, "Ro", seed=0)
    fl = run.flow
    s = up.samples_from_flow(fl)
    F, T = fl.hydrodynamic_forces(include_rate=False)
    N = run.n_grains
    entry_sum = np.zeros((N, 3))
    np.add.at(entry_sum, s.entry_grain, s.entry_force)
    moment = np.zeros((N, 3, 3))
    np.add.at(moment, s.entry_grain, s.entry_moment)
    T_moment = -np.einsum("aik,jik->ja", EPS, moment)           # T_j = −∫ r × f_j = −ε : ∫ r ⊗ f_j
    L = run.box
    centres = np.array([[0.5, 0.5], [1.2, 1.7]])
    avg = up.gaussian_average_fields(centres, s.nodes, s.volumes, s.alpha, s.u, s.grain_x,
                                     np.full(N, np.pi / 6), s.grain_v, s.grain_drag, std=1.0, period=(L, L))
    st = up.stress_averages(s, centres, std=1.0, period=(L, L))
    return {"n_nodes": int(s.nodes.shape[0]),
            "force_vs_flow": float(np.abs(s.grain_drag - F).max() / np.abs(F).max()),
            "entries_vs_drag": float(np.abs(entry_sum + s.grain_drag).max() / np.abs(F).max()),
            "moment_vs_torque": float(np.abs(T_moment - T).max() / np.abs(T).max()),
            "balance": float(abs(s.grain_drag[:, 0].sum() - run.G * L**3) / (run.G * L**3)),
            "u_integral": (s.volumes @ s.u).tolist(), "u_integral_flow": (fl.mean_velocity() * L**3).tolist(),
            "alpha_volume": float(s.volumes @ s.alpha), "phi_alpha": run.phi_alpha * L**3,
            "phi_grains": avg.phi_grains.tolist(), "drag_density": avg.drag_density.tolist(),
            "u_f": avg.u_f.tolist(), "S_p": st.S_p.tolist(), "S_f": st.S_f.tolist(),
            "dimensionless": run.drag_dimensionless()}


if __name__ == "__main__":
    which = sys.argv[1:] or ["couette", "array", "shear"]
    res = {"ranks": comm.size}
    for name in which:
        cases = {"couette": lambda: [couette(1e-10), couette(1.0)], "array": array, "shear": shear}
        res[name] = cases[name]()
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
