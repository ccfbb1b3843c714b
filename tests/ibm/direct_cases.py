"""Cases of the direct forcing (IBMFlow(scheme="fractional", forcing="direct")), run on 1 or 2 ranks by
test_ibm_direct.py; prints one JSON line (rank 0).

- transient: a cylinder moving (translation + rotation) through a periodic box of fluid at rest with
  convection (the case of fractional_cases.py): ΣF_j without the rate term against −ρ d/dt ∫ ũ, ∫ f_h
  against ρ d/dt ∫ ũ, and the interior slip |ũ − U|/|U| at the α2 = 1 nodes after each step, for
  k forcing iterations of the update ``update`` (anderson, richardson) towards the fixed point ``target``
  (rigid, blend), optionally stopped at ``tol``.
- taylor_green: the decaying Taylor–Green vortex (exact Navier–Stokes) without grains, direct forcing
  selected: L² velocity error at T for Δt halved twice, BDF2.
- couette: plane Couette flow with a moving wall, direct forcing selected, no grain: the exact linear
  profile u = U y.
- compare: square array of cylinders (c = 0.2, Sangani & Acrivos 1982: F/(ηU) = 51.53), Stokes, driven
  by G = e_x from rest to steady state, penalty vs direct at the same Δt_f.
"""

import json
import sys
import time

import dolfinx_solver  # noqa: F401
import numpy as np
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.ibm.fluid import IBMFlow
from vansfem.ibm.indicator import InterfaceModel
from vansfem.ibm.validation import SANGANI_ACRIVOS_SQUARE

comm = MPI.COMM_WORLD


def l2(e) -> float:
    return float(np.sqrt(comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(e, e) * ufl.dx)), op=MPI.SUM)))


def transient(iterations=(1, 3, 10), convection: str = "explicit", n: int = 24, steps: int = 4,
              blend: bool = False, update: str = "anderson", tol: float = 0.0, eta: float = 0.05,
              target: str = "half") -> dict:
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    h = 1.0 / n
    rho, dt = 2.0, 0.02
    out = {}
    for k_it in iterations:
        fl = IBMFlow(msh, rho, eta, InterfaceModel.ro(h), dt=dt, lower=[0, 0], upper=[1, 1],
                     periodic=(True, True), inertia=True, bdf=2, scheme="fractional", convection=convection,
                     forcing="direct", forcing_iterations=k_it, forcing_blend=blend, forcing_update=update,
                     forcing_target=target, forcing_tol=tol,
                     prefix=f"dtr{convection[0]}{k_it}{'b' if blend else ''}{update[0]}{target[0]}_")
        x = np.array([[0.4, 0.45]])
        v = np.array([[0.3, 0.1]])
        om = np.array([1.5])
        R = 0.15
        fl.set_grains(x, [R], v, om)
        res = []
        P = [np.zeros(2)]
        for k in range(steps):
            x = x + dt * v
            fl.set_grains(x, [R], v, om)
            fl.step()
            P.append(fl.mean_velocity() * rho)              # |Ω| = 1
            dP = (P[-1] - P[-2]) / dt if k == 0 else (1.5 * P[-1] - 2 * P[-2] + 0.5 * P[-3]) / dt
            F_no_rate, _ = fl.hydrodynamic_forces(include_rate=False)
            F, T = fl.hydrodynamic_forces()
            res.append({"F_no_rate": F_no_rate[0, :2].tolist(), "F": F[0, :2].tolist(), "T": float(T[0, 2]),
                        "dPdt": dP.tolist(), "forcing": fl.forcing_total().tolist(),
                        "slip": fl.interior_slip(), "iterations": fl.iterations,
                        "assemblies": fl._velocity_assemblies})
        out[str(k_it)] = res
    return out


def transient_implicit(steps: int = 4) -> dict:
    return transient(iterations=(3,), convection="implicit", steps=steps)


def transient_tol(steps: int = 3) -> dict:
    """Anderson iterations until the forced-node residual is 5·10⁻⁴ of |U| (at most 40 solves)."""
    return transient(iterations=(40,), tol=5e-4, steps=steps)


def transient_multidirect() -> dict:
    """The plain multidirect iteration of the first version (rigid target, Richardson)."""
    return transient(iterations=(3,), update="richardson", target="rigid", steps=2)


def transient_blendtarget() -> dict:
    """The blend fixed point (ũ = U where α2 = 1, α2-blend of U and the prediction across the shell)."""
    return transient(iterations=(3,), target="blend", steps=2)


def transient_blend(steps: int = 4) -> dict:
    return transient(iterations=(1,), blend=True, steps=steps)


def ringing(steps: int = 8, dts=(0.02, 0.01, 0.005), T: float = 0.16) -> dict:
    """F·v of the impulsively started moving cylinder (the transient case) for rigid grains of three kinds.

    {"penalty_stiff_bdf2", "penalty_stiff_bdf1" (τ = Δt/100), "multidirect_k10" and "anderson_k3"}: F·v over
    ``steps`` steps of Δt = 0.02; "dt": multidirect k = 10 at the Δt of ``dts`` to the time T, F·v every 0.02.
    """
    n, rho = 24, 2.0
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)

    def run(name, dt, n_steps, every=1, **kw):
        fl = IBMFlow(msh, rho, 0.05, InterfaceModel.ro(1.0 / n), dt=dt, lower=[0, 0], upper=[1, 1],
                     periodic=(True, True), inertia=True, scheme="fractional", convection="explicit",
                     prefix=f"ring{name}_", **kw)
        x, v, om = np.array([[0.4, 0.45]]), np.array([[0.3, 0.1]]), np.array([1.5])
        fl.set_grains(x, [0.15], v, om)
        out = []
        for k in range(n_steps):
            x = x + dt * v
            fl.set_grains(x, [0.15], v, om)
            fl.step()
            if (k + 1) % every == 0:
                out.append(float(fl.hydrodynamic_forces()[0][0, :2] @ v[0]))
        return out

    direct = {"forcing": "direct", "forcing_iterations": 10, "forcing_update": "richardson",
              "forcing_target": "rigid"}
    res = {"penalty_stiff_bdf2": run("p2", 0.02, steps, penalty_time=0.02 / 100),
           "penalty_stiff_bdf1": run("p1", 0.02, steps, penalty_time=0.02 / 100, bdf=1),
           "multidirect_k10": run("m10", 0.02, steps, **direct),
           "blend_anderson_k3": run("a3", 0.02, steps, forcing="direct", forcing_iterations=3,
                                    forcing_target="blend")}
    res["dt"] = {str(dt): run(f"dt{int(round(1 / dt))}", dt, int(round(T / dt)), int(round(0.02 / dt)),
                              **direct) for dt in dts}
    return res


def taylor_green(n: int = 16, nu: float = 0.05, T: float = 0.2, dts=(0.04, 0.02, 0.01)) -> dict:
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    rho, k = 1.0, 2 * np.pi

    def u_exact(t):
        return lambda x: np.exp(-2 * nu * k * k * t) * np.vstack(
            [np.sin(k * x[0]) * np.cos(k * x[1]), -np.cos(k * x[0]) * np.sin(k * x[1])])

    def p_exact(t):
        return lambda x: rho / 4 * np.exp(-4 * nu * k * k * t) * (np.cos(2 * k * x[0]) + np.cos(2 * k * x[1]))

    out = {"dt": list(dts)}
    for forcing in ("penalty", "direct"):
        errs = []
        for dt in dts:
            fl = IBMFlow(msh, rho, nu * rho, InterfaceModel.ro(1.0 / n), dt, lower=[0, 0], upper=[1, 1],
                         periodic=(True, True), inertia=True, bdf=2, scheme="fractional",
                         convection="explicit", forcing=forcing, forcing_iterations=2,
                         prefix=f"dtg{forcing[0]}_{int(round(1 / dt))}_")
            fl.set_state(u_exact(0.0), p_exact(0.0))
            for _ in range(int(round(T / dt))):
                fl.step()
            ue = fem.Function(fl.V)
            ue.interpolate(u_exact(T))
            errs.append(l2(fl.velocity() - ue) / l2(ue))
        out[forcing] = errs
    return out


def couette() -> dict:
    """Plane Couette flow, periodic in x, u = 0 at y = 0, u = U e_x at y = 1, from rest (t = 4)."""
    n = 8
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    msh.topology.create_connectivity(1, 2)
    bottom = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[1], 0))
    top = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[1], 1))
    U = 0.7
    fl = IBMFlow(msh, 1.0, 1.0, InterfaceModel.ro(1.0 / n), dt=0.05, lower=[0, 0], upper=[1, 1],
                 periodic=(True, False), noslip=bottom, velocity_bcs=[(top, (U, 0.0))], inertia=True,
                 scheme="fractional", convection="explicit", forcing="direct", forcing_iterations=2,
                 prefix="dcouette_")
    for _ in range(80):
        fl.step()
    ue = fem.Function(fl.V)
    ue.interpolate(lambda x: np.vstack([U * x[1], 0 * x[1]]))
    return {"rel_l2": l2(fl.velocity() - ue) / l2(ue), "assemblies": fl._velocity_assemblies}


def compare(d_over_dx: float = 20.0, penalty_number: float = 10.0, steps: int = 400,
            iterations: int = 3, only: tuple = ()) -> dict:
    """Cylinder array c = 0.2, R_o, σ = Δx, Stokes, G = e_x from rest; Δt_f = ρΔx²/(Λη) for both."""
    c = 0.2
    radius = np.sqrt(c / np.pi)
    n = max(int(round(d_over_dx / (2 * radius))), 2)
    h = 1.0 / n
    dt = h * h / penalty_number
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    ref = SANGANI_ACRIVOS_SQUARE[0.2]
    out = {"d_over_dx": 2 * radius / h, "dt": dt, "penalty_number": penalty_number, "steps": steps,
           "reference": ref}
    runs = {"penalty": {"forcing": "penalty"},
            "direct_k1": {"forcing": "direct"},
            f"direct_k{iterations}": {"forcing": "direct", "forcing_iterations": iterations},
            f"direct_k{iterations}_multidirect": {"forcing": "direct", "forcing_iterations": iterations,
                                                  "forcing_update": "richardson", "forcing_target": "rigid"},
            f"direct_k{iterations}_rigid": {"forcing": "direct", "forcing_iterations": iterations,
                                            "forcing_target": "rigid"},
            f"direct_k{iterations}_blendtarget": {"forcing": "direct", "forcing_iterations": iterations,
                                                  "forcing_target": "blend"},
            f"direct_k{iterations}_half": {"forcing": "direct", "forcing_iterations": iterations,
                                           "forcing_target": "half"},
            "direct_k1_blend": {"forcing": "direct", "forcing_blend": True}}
    for name, kw in runs.items():
        if only and name not in only:
            continue
        forcing = kw["forcing"]
        fl = IBMFlow(msh, 1.0, 1.0, InterfaceModel.ro(h), dt, lower=[0, 0], upper=[1, 1],
                     periodic=(True, True), pressure_gradient=[1.0, 0.0], inertia=False, bdf=2,
                     scheme="fractional", prefix=f"dcmp{name}_", **kw)
        fl.set_grains(np.array([[0.5, 0.5]]), np.array([radius]))
        t0 = time.perf_counter()
        hist = []
        for _ in range(steps):
            fl.step()
            hist.append(float(fl.mean_velocity()[0]))
        sec = time.perf_counter() - t0
        U = hist[-1]
        F = float(fl.hydrodynamic_forces(include_rate=False)[0][0, 0])
        # the fixed grain's interior: max |ũ| at the α2 = 1 nodes (direct) relative to the mean velocity
        inner = None
        if forcing == "direct":
            nn = fl._nodal.n2_owned
            ins = fl._alpha2[:nn] >= 1 - 1e-12
            um = float(np.max(np.linalg.norm(fl._ut.x.array.reshape(-1, 2)[:nn][ins], axis=1), initial=0.0))
            inner = comm.allreduce(um, op=MPI.MAX) / U
        # steady: F = G|Ω| = 1 (the balance), F/(ηU) from the drag on the grain
        solves = fl.iterations.get("velocity_solves", 1)
        out[name] = {"K": F / U, "error": (F / U) / ref - 1, "F": F, "velocity_solves_last": solves,
                     "U_change_last": abs(hist[-1] - hist[-2]) / abs(hist[-1]), "seconds": sec,
                     "interior_u": inner}
    return out


if __name__ == "__main__":
    which = sys.argv[1:] or ["transient", "transient_implicit", "transient_blend", "taylor_green", "couette"]
    res = {"ranks": comm.size}
    for name in which:
        fn, _, arg = name.partition(":")
        kw = json.loads(arg) if arg else {}
        res[fn] = globals()[fn](**kw)
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
