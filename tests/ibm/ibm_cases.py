"""IBM fluid cases run on 1 or 2 ranks by test_ibm_flow.py; prints one JSON line (rank 0).

- array2d: square array of cylinders, c = 0.2, R_o, σ = Δx, Λ = 1000, d/Δx ≈ 10, 20, 40
  (Sangani & Acrivos 1982: F/(ηU) = 51.53), with the force balance ΣF = G|Ω|.
- array3d: simple cubic array of spheres, φ = 0.216, uniform mesh, d/Δx ≈ 5 (Zick & Homsy 1982:
  K = 7.442), a coarse run for the 1-vs-2-rank comparison and the balance.
- transient: a cylinder moving (translation + rotation) through a periodic box of fluid at rest,
  3 BDF2 steps with convection: the fluid momentum change equals −ΣF_j (no rate term) and the
  grain forces with the rate term equal −d/dt of the momentum outside the grains.
- volume: ∫ α_h dV of the P1 interpolant of one sphere on n³ boxes, against the exact volume.
"""

import json
import sys

import dolfinx_solver  # noqa: F401
import numpy as np
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.ibm.fluid import IBMFlow
from vansfem.ibm.indicator import InterfaceModel, solid_volume
from vansfem.ibm.validation import cylinder_array, sphere_array

comm = MPI.COMM_WORLD


def transient():
    n = 24
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    h = 1.0 / n
    rho, eta, dt = 2.0, 0.05, 0.02
    fl = IBMFlow(msh, rho, eta, InterfaceModel.ro(h), dt=dt, lower=[0, 0], upper=[1, 1],
                 periodic=(True, True), inertia=True, bdf=2, prefix="tr_")
    x = np.array([[0.4, 0.45]])
    v = np.array([[0.3, 0.1]])
    om = np.array([1.5])
    R = 0.15
    fl.set_grains(x, [R], v, om)              # t^0 (fluid at rest)
    vol = 1.0
    out = []
    p_prev = [np.zeros(2)]
    for k in range(3):
        x = x + dt * v
        fl.set_grains(x, [R], v, om)          # t^{k+1}
        fl.step()
        P = fl.mean_velocity() * vol * rho    # fluid momentum (whole box, including inside the grain)
        p_prev.append(P)
        F_no_rate, _ = fl.hydrodynamic_forces(include_rate=False)
        F, T = fl.hydrodynamic_forces()
        if k == 0:
            dP = (p_prev[-1] - p_prev[-2]) / dt
        else:
            dP = (1.5 * p_prev[-1] - 2 * p_prev[-2] + 0.5 * p_prev[-3]) / dt
        out.append({"F_no_rate": F_no_rate[0, :2].tolist(), "F": F[0, :2].tolist(), "T": float(T[0, 2]),
                    "dPdt": dP.tolist(), "forcing": fl.forcing_total().tolist()})
    return out


def volume(n):
    """2D: ∫ α_h dA of one disc (R = 0.25, R_o, σ = 0.05) on an n × n crossed mesh."""
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    V = fem.functionspace(msh, ("Lagrange", 1))
    from vansfem.ibm.indicator import GrainIndicator

    model = InterfaceModel.ro(0.05)
    ind = GrainIndicator(V.tabulate_dof_coordinates(), model)
    ind.update(np.array([[0.4731, 0.5213, 0.0]]), np.array([0.25]))
    a = fem.Function(V)
    a.x.array[:] = ind.alpha
    val = comm.allreduce(fem.assemble_scalar(fem.form(a * ufl.dx)), op=MPI.SUM)
    return {"n": n, "volume": val, "exact": float(solid_volume(0.25, model, dim=2))}


if __name__ == "__main__":
    which = sys.argv[1:] or ["array2d", "array3d", "transient", "volume"]
    res = {"ranks": comm.size}
    if "array2d" in which:
        res["array2d"] = [cylinder_array(0.2, dd).as_dict() for dd in (10, 20, 40)]
    if "array3d" in which:
        res["array3d"] = sphere_array(0.216, 5).as_dict()
    if "transient" in which:
        res["transient"] = transient()
    if "volume" in which:
        res["volume"] = [volume(n) for n in (32, 64, 128, 256)]
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
