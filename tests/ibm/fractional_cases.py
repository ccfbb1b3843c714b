"""Cases of the fractional-step IBM fluid, run on 1 or 2 ranks by test_ibm_fractional.py (one JSON line).

- taylor_green: 2D decaying Taylor–Green vortex in the fully periodic unit square with convection,
  u = e^{−2νk²t} (sin kx cos ky, −cos kx sin ky), p = (ρ/4) e^{−4νk²t} (cos 2kx + cos 2ky), k = 2π
  (an exact Navier–Stokes solution); L² velocity error at t = T for Δt halved 3 times, P2 on a fine
  mesh, BDF1 and BDF2 (rotational), and monolithic BDF2 for reference.
- cylinder: square array of cylinders (c = 0.2, R_o, σ = Δx) driven by G = e_x from rest, Stokes,
  fixed penalty time τ; the drag at t = T for both schemes and Δt halved, and the steady state of the
  fractional scheme against the monolithic steady solve.
- transient: a cylinder moving through fluid at rest in a periodic box with convection (the case of
  ibm_cases.py) with the fractional scheme: ΣF_j without the rate term against −ρ d/dt ∫ u.
- rest: a closed 2D box (no-slip walls and floor, traction-free top) under gravity, fluid and a grain
  at rest: the hydrostatic state must stay at rest.
"""

import json
import sys

import dolfinx_solver  # noqa: F401
import numpy as np
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.ibm.fluid import IBMFlow
from vansfem.ibm.indicator import InterfaceModel

comm = MPI.COMM_WORLD


def l2(e) -> float:
    return float(np.sqrt(comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(e, e) * ufl.dx)), op=MPI.SUM)))


def taylor_green_quick() -> dict:
    return taylor_green(n=16, dts=(0.04, 0.02, 0.01), schemes=(("fractional", 2), ("explicit", 2)))


def taylor_green(n: int = 24, nu: float = 0.05, T: float = 0.2, dts=(0.04, 0.02, 0.01, 0.005),
                 schemes=(("fractional", 2), ("fractional", 1), ("monolithic", 2))) -> dict:
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    rho = 1.0
    k = 2 * np.pi

    def u_exact(t):
        return lambda x: np.exp(-2 * nu * k * k * t) * np.vstack(
            [np.sin(k * x[0]) * np.cos(k * x[1]), -np.cos(k * x[0]) * np.sin(k * x[1])])

    def p_exact(t):
        return lambda x: rho / 4 * np.exp(-4 * nu * k * k * t) * (np.cos(2 * k * x[0]) + np.cos(2 * k * x[1]))

    out = {}
    for scheme, bdf in schemes:
        errs = []
        for dt in dts:
            fl = IBMFlow(msh, rho, nu * rho, InterfaceModel.ro(1.0 / n), dt, lower=[0, 0], upper=[1, 1],
                         periodic=(True, True), inertia=True, bdf=bdf,
                         scheme="monolithic" if scheme == "monolithic" else "fractional",
                         convection="explicit" if scheme == "explicit" else "implicit",
                         prefix=f"tg{n}{scheme[0]}{bdf}_{int(round(1 / dt))}_")
            fl.set_state(u_exact(0.0), p_exact(0.0))
            for _ in range(int(round(T / dt))):
                fl.step()
            ue = fem.Function(fl.V)
            ue.interpolate(u_exact(T))
            errs.append(l2(fl.velocity() - ue) / l2(ue))
        out[f"{scheme}_bdf{bdf}"] = errs
    out["dt"] = list(dts)
    return out


def _cylinder_flow(n: int, dt: float, tau: float, scheme: str, tag: str) -> IBMFlow:
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    fl = IBMFlow(msh, 1.0, 1.0, InterfaceModel.ro(1.0 / n), dt, lower=[0, 0], upper=[1, 1],
                 periodic=(True, True), pressure_gradient=[1.0, 0.0], inertia=False, bdf=2,
                 penalty_time=tau, scheme=scheme, prefix=f"cy{tag}_")
    fl.set_grains(np.array([[0.5, 0.5]]), np.array([np.sqrt(0.2 / np.pi)]))
    return fl


def cylinder(n: int = 20, T: float = 0.02, tau: float = 4e-3, dts=(0.004, 0.002, 0.001, 0.0005)) -> dict:
    """Fixed τ (the penalised model does not change with Δt; Δt ≤ τ), then τ = Δt (the default)."""
    out = {"dt": list(dts), "T": T, "tau": tau}
    for key, fixed in (("", True), ("tau_dt_", False)):
        for scheme in ("monolithic", "fractional"):
            F, U = [], []
            for dt in dts:
                fl = _cylinder_flow(n, dt, tau if fixed else dt, scheme,
                                    f"{key}{scheme[0]}{int(round(1 / dt))}")
                for _ in range(int(round(T / dt))):
                    fl.step()
                F.append(float(fl.hydrodynamic_forces(include_rate=False)[0][0, 0]))
                U.append(float(fl.mean_velocity()[0]))
            out[key + scheme] = {"F": F, "U": U}
    # steady state: fractional steps with τ = Δt until the drag stops changing, against solve_steady
    dt = 0.01
    fl = _cylinder_flow(n, dt, dt, "fractional", "steady_f")
    hist = []
    for _ in range(200):
        fl.step()
        hist.append(float(fl.hydrodynamic_forces(include_rate=False)[0][0, 0]))
    st = _cylinder_flow(n, dt, dt, "monolithic", "steady_m")
    st.solve_steady()
    out["steady"] = {"F_fractional": hist[-1], "F_change_last_step": abs(hist[-1] - hist[-2]),
                     "U_fractional": float(fl.mean_velocity()[0]),
                     "F_monolithic": float(st.hydrodynamic_forces(include_rate=False)[0][0, 0]),
                     "U_monolithic": float(st.mean_velocity()[0])}
    return out


def transient_explicit() -> list[dict]:
    return transient("explicit")


def transient(convection: str = "implicit") -> list[dict]:
    n = 24
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    h = 1.0 / n
    rho, dt = 2.0, 0.02
    fl = IBMFlow(msh, rho, 0.05, InterfaceModel.ro(h), dt=dt, lower=[0, 0], upper=[1, 1],
                 periodic=(True, True), inertia=True, bdf=2, scheme="fractional", convection=convection,
                 prefix=f"ftr{convection[0]}_")
    x = np.array([[0.4, 0.45]])
    v = np.array([[0.3, 0.1]])
    om = np.array([1.5])
    R = 0.15
    fl.set_grains(x, [R], v, om)
    out = []
    P = [np.zeros(2)]
    for k in range(4):
        x = x + dt * v
        fl.set_grains(x, [R], v, om)
        fl.step()
        P.append(fl.mean_velocity() * rho)              # |Ω| = 1
        dP = (P[-1] - P[-2]) / dt if k == 0 else (1.5 * P[-1] - 2 * P[-2] + 0.5 * P[-3]) / dt
        F_no_rate, _ = fl.hydrodynamic_forces(include_rate=False)
        F, T = fl.hydrodynamic_forces()
        out.append({"F_no_rate": F_no_rate[0, :2].tolist(), "F": F[0, :2].tolist(), "T": float(T[0, 2]),
                    "dPdt": dP.tolist(), "forcing": fl.forcing_total().tolist(), "iterations": fl.iterations})
    return out


def rest() -> dict:
    n = 16
    msh = mesh.create_rectangle(comm, [[0, 0], [1, 1]], [n, n], diagonal=mesh.DiagonalType.crossed)
    msh.topology.create_connectivity(1, 2)
    walls = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[0], 0) | np.isclose(x[0], 1)
                                          | np.isclose(x[1], 0))
    fl = IBMFlow(msh, 1.0, 0.1, InterfaceModel.ro(1.0 / n), dt=0.01, noslip=walls, gravity=[0.0, -9.81],
                 inertia=True, scheme="fractional", prefix="rest_")
    fl.set_grains(np.array([[0.5, 0.3]]), np.array([0.15]))
    for _ in range(5):
        fl.step()
    umax = comm.allreduce(float(np.max(np.abs(fl.u_n.x.array), initial=0.0)), op=MPI.MAX)
    return {"umax": umax, "gdt": 9.81 * 0.01, "traction": bool(fl._has_traction)}


def couette(dt: float = 0.05, steps: int = 80) -> dict:
    """Plane Couette flow, periodic in x, u = 0 at y = 0 and u = U e_x at y = 1 (velocity_bcs), from rest.

    The steady state u = U y e_x (quadratic-exact for P2) is reached to e^{−π²νt} ≈ 10⁻¹⁷ at t = 4 (Δt = 0.05,
    80 steps). With Δt = 0.1 the BDF2 root of the slowest mode (z = −π²νΔt ≈ −1) has |r| = (0.5/(1.5 − z))^½
    ≈ 0.45, so 40 steps leave ≈ 10⁻¹⁴ of it: the same steady state.
    """
    n = 8
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    msh.topology.create_connectivity(1, 2)
    bottom = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[1], 0))
    top = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[1], 1))
    U = 0.7
    fl = IBMFlow(msh, 1.0, 1.0, InterfaceModel.ro(1.0 / n), dt=dt, lower=[0, 0], upper=[1, 1],
                 periodic=(True, False), noslip=bottom, velocity_bcs=[(top, (U, 0.0))], inertia=True,
                 scheme="fractional", prefix="couette_")
    for _ in range(steps):
        fl.step()
    ue = fem.Function(fl.V)
    ue.interpolate(lambda x: np.vstack([U * x[1], 0 * x[1]]))
    return {"rel_l2": l2(fl.velocity() - ue) / l2(ue), "traction": bool(fl._has_traction)}


if __name__ == "__main__":
    which = sys.argv[1:] or ["taylor_green", "cylinder", "transient", "rest"]
    res = {"ranks": comm.size}
    for name in which:
        fn, _, arg = name.partition(":")           # name or name:{json keyword arguments}
        res[fn] = globals()[fn](**(json.loads(arg) if arg else {}))
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))
