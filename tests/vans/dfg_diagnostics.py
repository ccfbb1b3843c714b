"""Energy diagnostics of the semi-implicit convection on the DFG 2D-2 channel (docs/theory.md §5.1).

Runs DFG 2D-2 from rest (U_m = 1.5, Re = 100, ε ≡ 1, β = 0, BDF2) and prints per step c_D, c_L, the
kinetic energy, max_K |u|_K/h_K (the CFL number per unit Δt, vansfem.vans.timestep), max |∇·u_h|
(DG1 interpolant, and where), the energy the conservative volume term creates, ∫(−½(∇·u*)|u|²)₊, and
the outflow's outgoing and backflow fluxes ½∮(u*·n)±|u|². ``--variant`` replaces the "extrapolated"
inertia by a test form: ``cons+backflow`` (the conservative volume term with a backflow stabilisation
−½∮(u*·n)₋ u·v on the outflow) or ``skew-full-boundary`` (the skew-symmetric volume term with the
full boundary term ½∮(u*·n) u·v).

    python tests/vans/dfg_diagnostics.py --convection extrapolated-conservative --dt 0.01 --steps 24
    python tests/vans/dfg_diagnostics.py --variant cons+backflow --dt 0.01 --steps 24
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import dolfinx_solver  # noqa: E402, F401
import numpy as np  # noqa: E402
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from mpi4py import MPI  # noqa: E402

from meshes.dfg import dfg_channel  # noqa: E402
from vansfem.vans import forms  # noqa: E402
from vansfem.vans.boundary import NoSlip, Pressure, Velocity  # noqa: E402


def variant_inertia(variant: str):
    """An inertia form for ``convection="extrapolated"`` (see the module docstring)."""
    original = forms.inertia

    def inertia(convection, c, u, v, dx, open_boundaries=()):
        if convection != "extrapolated":
            return original(convection, c, u, v, dx, open_boundaries)
        dudt = c.inv_dt * (c.a0 * c.eps * u + c.a1 * c.eps_n * c.u_n + c.a2 * c.eps_nm1 * c.u_nm1)
        us = forms.extrapolated_velocity(c)
        n = ufl.FacetNormal(dx.ufl_domain())
        if variant == "cons+backflow":
            F = c.rho * ufl.inner(dudt, v) * dx + c.rho * ufl.inner(ufl.div(c.eps * ufl.outer(u, us)), v) * dx
            for ds_i in open_boundaries:
                F -= 0.5 * c.rho * c.eps * ufl.min_value(ufl.inner(us, n), 0.0) * ufl.inner(u, v) * ds_i
            return F
        F = c.rho * ufl.inner(dudt, v) * dx
        F -= 0.5 * c.rho * forms.time_derivative_eps(c) * ufl.inner(u, v) * dx
        F += 0.5 * c.rho * c.eps * (ufl.inner(ufl.dot(ufl.grad(u), us), v)
                                    - ufl.inner(ufl.dot(ufl.grad(v), us), u)) * dx
        for ds_i in open_boundaries:
            F += 0.5 * c.rho * c.eps * ufl.inner(us, n) * ufl.inner(u, v) * ds_i
        return F

    return inertia


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--convection", default="extrapolated")
    ap.add_argument("--variant", choices=["cons+backflow", "skew-full-boundary"], default=None)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--steps", type=int, default=24)
    ap.add_argument("--h-cylinder", type=float, default=0.004)
    args = ap.parse_args(argv)
    if args.variant:
        forms.inertia = variant_inertia(args.variant)
        args.convection = "extrapolated"
    from vansfem.vans.solver import VANSSolver
    from vansfem.vans.timestep import cell_diameters, cfl_number

    comm = MPI.COMM_WORLD
    tm = dfg_channel(comm, h_cylinder=args.h_cylinder, h_far=0.03, order=2)
    H, Um, D = 0.41, 1.5, 0.1

    def inflow(x):
        return np.vstack([4 * Um * x[1] * (H - x[1]) / H**2, np.zeros_like(x[0])])

    s = VANSSolver(tm, [Velocity("inflow", inflow), NoSlip("walls"), NoSlip("cylinder"),
                        Pressure("outflow", 0.0)], rho=1.0, eta=1e-3, convection=args.convection)
    s.set_particle_fields(eps=1.0, beta=0.0)
    s.initialise()
    # u* of the step just taken is (1+ω)u^{n} − ω u^{n−1} with the histories before the shift; after
    # the step the solver's u_n, u_nm1 hold u^{n+1}, u^n: keep copies to rebuild it
    u_a, u_b = fem.Function(s.V), fem.Function(s.V)
    e0, e1 = fem.Constant(tm.mesh, 1.0), fem.Constant(tm.mesh, 0.0)
    us = e0 * u_a + e1 * u_b
    u = s.u
    n = ufl.FacetNormal(tm.mesh)
    dx = ufl.dx(domain=tm.mesh, metadata={"quadrature_degree": 6})
    ds_out = ufl.Measure("ds", domain=tm.mesh, subdomain_data=tm.facet_tags)(tm.facet_names["outflow"])
    diag = {
        "E": fem.form(0.5 * ufl.inner(u, u) * dx),
        "created": fem.form(ufl.max_value(-0.5 * ufl.div(us) * ufl.inner(u, u), 0.0) * dx),
        "out": fem.form(0.5 * ufl.max_value(ufl.inner(us, n), 0.0) * ufl.inner(u, u) * ds_out),
        "back": fem.form(0.5 * ufl.min_value(ufl.inner(us, n), 0.0) * ufl.inner(u, u) * ds_out),
    }
    DG1 = fem.functionspace(tm.mesh, ("DG", 1))
    div = fem.Function(DG1)
    div_expr = fem.Expression(ufl.div(u), DG1.element.interpolation_points)
    xdg = DG1.tabulate_dof_coordinates()
    h = cell_diameters(tm.mesh)
    if comm.rank == 0:
        print(f"# {args.convection}{' / ' + args.variant if args.variant else ''}, dt = {args.dt}, "
              f"{s.num_dofs} dofs")
        print("step t c_D c_L E max|u|/h max|div u| at created out back")
    for k in range(args.steps):
        u_a.x.array[:], u_b.x.array[:] = s.u_n.x.array, s.u_nm1.x.array
        s.step(args.dt)
        e0.value, e1.value = s._e0.value, s._e1.value
        F = s.boundary_force("cylinder")
        val = {key: comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM) for key, f in diag.items()}
        div.interpolate(div_expr)
        loc = (0.0, 0.0, 0.0)
        if div.x.array.size:
            i = int(np.argmax(np.abs(div.x.array)))
            loc = (float(abs(div.x.array[i])), float(xdg[i, 0]), float(xdg[i, 1]))
        best = max(comm.allgather(loc))
        rate = cfl_number(s.u, 1.0, h)
        cd, cl = 2 * F[0] / ((2 * Um / 3) ** 2 * D), 2 * F[1] / ((2 * Um / 3) ** 2 * D)
        if comm.rank == 0:
            print(f"{k + 1} {s.t:.4f} {cd:.5g} {cl:.4g} {val['E']:.4g} {rate:.4g} {best[0]:.3g} "
                  f"({best[1]:.3f},{best[2]:.3f}) {val['created']:.3g} {val['out']:.3g} {val['back']:.3g}",
                  flush=True)
        if not np.isfinite(cd) or abs(cd) > 1e12:
            break
    s.destroy()


if __name__ == "__main__":
    main()
