"""Manufactured solutions of the VANS equations (model A and B, 2D and 3D, steady or transient).

The exact fields live on the unit square/cube. The fluid fraction varies smoothly in space (and in time
for the transient case) within about [0.4, 0.9]; β > 0 varies in space; the velocity is built so that
the mass equation holds exactly and u·n = 0 on the boundary (so the Dirichlet data are compatible
with ∫∂ε/∂t = 0 in the closed box):

    ε = ε₀(x) + a(t) ∇·G(x),      ε u = −a'(t) G(x) + b(t) curl ψ(x),

with G·n = 0 and ψ (2D stream function) or A (3D vector potential) vanishing on ∂Ω. Then
∂ε/∂t + ∇·(εu) = a'∇·G − a'∇·G + b ∇·curl ψ = 0. The momentum source f is the *strong* residual of
docs/design.md §4 written here independently of the weak forms in :mod:`vansfem.vans.forms`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import ufl

__all__ = ["ManufacturedSolution", "manufactured_solution", "strong_momentum_residual"]


@dataclass
class ManufacturedSolution:
    """Exact fields as UFL expressions of the spatial coordinate and the time Constant ``t``.

    Attributes:
        u: velocity [m s⁻¹]. p: pressure [Pa]. eps: fluid fraction. beta: drag coefficient.
        vp: particle velocity. f: force density that makes (u, p) solve the equations.
        t: the time Constant the expressions depend on.
    """

    u: Any
    p: Any
    eps: Any
    beta: Any
    vp: Any
    f: Any
    t: Any


def strong_momentum_residual(model: str, u: Any, p: Any, eps: Any, beta: Any, vp: Any, rho: float,
                             eta: float, g: Any, viscosity: Callable[[Any], Any], dudt_eps: Any,
                             convection: bool = True) -> Any:
    """ρ[∂(εu)/∂t + ∇·(εu⊗u)] + ε_G∇p − ∇·(ε_V η_eff(∇u+∇uᵀ)) − b_g − β̃(⟨v⟩_p − u) (strong form).

    ``dudt_eps`` is ∂(εu)/∂t (given, since it needs the time derivative of the exact fields).
    """
    eta_eff = eta * viscosity(1.0 - eps)
    tau = eta_eff * (ufl.grad(u) + ufl.grad(u).T)
    r = rho * dudt_eps
    if convection:
        r = r + rho * ufl.div(eps * ufl.outer(u, u))
    if model == "A":
        return r + eps * ufl.grad(p) - ufl.div(eps * tau) - eps * rho * g - beta * (vp - u)
    if model == "B":
        return r + ufl.grad(p) - ufl.div(tau) - rho * g - beta / eps * (vp - u)
    raise ValueError(f"model must be 'A' or 'B', got {model!r}")


def manufactured_solution(msh: Any, t: Any, model: str = "A", rho: float = 1.0, eta: float = 1.0,
                          gravity: tuple[float, ...] | None = None,
                          viscosity: Callable[[Any], Any] | None = None, transient: bool = False,
                          convection: bool = True) -> ManufacturedSolution:
    """Build the manufactured solution on the unit square (2D) or cube (3D).

    Args:
        msh: dolfinx mesh of [0, 1]^d.
        t: a dolfinx Constant holding the time (the expressions depend on it).
        model: "A" or "B".
        rho: fluid density ρ_f.
        eta: viscosity η.
        gravity: g (default (0, −1[, 0])).
        viscosity: φ ↦ η_eff/η (default order-3 series (3.2)).
        transient: time-dependent ε and u if True (steady otherwise).
        convection: include ∇·(εu⊗u) in the source.

    Returns:
        ManufacturedSolution.
    """
    from vansfem.vans.closures import ViscosityLaw

    visc = viscosity if viscosity is not None else ViscosityLaw("series", order=3)
    gdim = msh.geometry.dim
    x = ufl.SpatialCoordinate(msh)
    pi = ufl.pi
    tv = ufl.variable(t)
    s = [ufl.sin(pi * x[i]) for i in range(gdim)]
    if transient:
        a = 0.015 * ufl.sin(2 * pi * tv)
        bt = 1.0 + 0.5 * ufl.sin(2 * pi * tv + 0.3)
        pt = 1.0 + 0.3 * ufl.cos(2 * pi * tv)
    else:
        a, bt, pt = 0.0 * tv, 1.0 + 0.0 * tv, 1.0 + 0.0 * tv
    if gdim == 2:
        eps0 = 0.65 + 0.15 * ufl.sin(pi * x[0] + 0.5) * ufl.cos(pi * x[1])
        G = ufl.as_vector((s[0] * ufl.cos(0.5 * pi * x[1]), s[1]))
        psi = s[0] * s[1] * (1.0 + 0.5 * x[0]) * 0.5
        curl = ufl.as_vector((psi.dx(1), -psi.dx(0)))
        p = pt * (ufl.cos(pi * x[0]) * ufl.sin(pi * x[1]) + 0.5 * x[0] ** 2)
        vp = ufl.as_vector((0.5 * ufl.sin(pi * x[1]), 0.5 * ufl.cos(pi * x[0])))
        g = ufl.as_vector(gravity if gravity is not None else (0.0, -1.0))
    elif gdim == 3:
        eps0 = 0.65 + 0.15 * ufl.sin(pi * x[0] + 0.5) * ufl.cos(pi * x[1]) * ufl.cos(0.5 * pi * x[2])
        G = ufl.as_vector((s[0] * ufl.cos(0.5 * pi * x[1]), s[1], s[2] * ufl.cos(0.5 * pi * x[0])))
        bub = s[0] * s[1] * s[2] * 0.5
        A = ufl.as_vector((bub * (1.0 + x[1]), bub * (1.0 - 0.5 * x[2]), bub * (1.0 + 0.5 * x[0])))
        curl = ufl.curl(A)
        p = pt * (ufl.cos(pi * x[0]) * ufl.sin(pi * x[1]) * ufl.cos(pi * x[2]) + 0.5 * x[0] ** 2)
        vp = ufl.as_vector((0.5 * ufl.sin(pi * x[1]), 0.5 * ufl.cos(pi * x[0]), 0.25 * s[2]))
        g = ufl.as_vector(gravity if gravity is not None else (0.0, -1.0, 0.0))
    else:
        raise ValueError(f"the manufactured solution needs a 2D or 3D mesh, got gdim={gdim}")
    dadt = ufl.diff(a, tv)
    eps = eps0 + a * ufl.div(G)
    eps_u = -dadt * G + bt * curl
    u = eps_u / eps
    beta = 5.0 * (1.0 + 0.5 * s[0] * s[1])
    dudt_eps = ufl.diff(eps_u, tv)
    f = strong_momentum_residual(model, u, p, eps, beta, vp, rho, eta, g, visc, dudt_eps, convection)
    return ManufacturedSolution(u=u, p=p, eps=eps, beta=beta, vp=vp, f=f, t=t)


def run_mms(
    n: int,
    dim: int = 2,
    model: str = "A",
    convection: str = "newton",
    transient: bool = False,
    dt: float | None = None,
    t_end: float = 0.5,
    solver: str | dict[str, Any] = "mumps",
    particle_degree: int = 3,
    quadrature_degree: int | None = None,
    comm: Any = None,
    rho: float = 1.0,
    eta: float = 1.0,
    cell: str | None = None,
) -> dict[str, Any]:
    """Solve the manufactured problem on an n^dim box and return its errors.

    Steady: one steady solve (Newton/Picard/linear per ``convection``). Transient: BDF2 from the exact
    state at t = 0 to ``t_end`` with step ``dt``; errors at t_end.

    Args:
        n: cells per direction.
        dim: 2 or 3.
        model: "A" or "B".
        convection: "newton", "extrapolated" or "none".
        transient: time-dependent problem if True.
        dt: time step (transient only).
        t_end: final time (transient only).
        solver: linear solver name or options dict.
        particle_degree: Lagrange degree of the ε, β, ⟨v⟩_p, f fields (3 keeps their interpolation
            error below the Taylor–Hood error).
        quadrature_degree: cell quadrature degree of the solver (default chosen by the solver).
        comm: communicator (default COMM_WORLD).
        rho: fluid density ρ_f.
        eta: viscosity η.
        cell: cell type of the box mesh (default triangles/tetrahedra; "quadrilateral", "hexahedron").

    Returns:
        dict with h, dofs, L2_u, H1_u (seminorm), L2_p (mean-free), steps, wall times.
    """
    import time as _time

    import dolfinx_solver  # noqa: F401
    import numpy as np
    from dolfinx import fem
    from mpi4py import MPI
    from petsc4py import PETSc

    from meshes.box import box_mesh
    from vansfem.vans.boundary import Velocity
    from vansfem.vans.solver import VANSSolver

    comm = MPI.COMM_WORLD if comm is None else comm
    t0 = _time.perf_counter()
    tm = box_mesh(comm, [n] * dim, cell=cell)
    msh = tm.mesh
    tc = fem.Constant(msh, PETSc.ScalarType(0.0))
    ms = manufactured_solution(msh, tc, model=model, rho=rho, eta=eta, transient=transient,
                               convection=convection != "none")
    gvec = (0.0, -1.0) if dim == 2 else (0.0, -1.0, 0.0)
    names = ["left", "right", "bottom", "top", "back", "front"][: 2 * dim]
    from vansfem.vans.closures import ViscosityLaw

    V_bc = fem.functionspace(msh, ("Lagrange", 2, (dim,)))
    u_bc = fem.Function(V_bc, name="u_bc")
    s = VANSSolver(tm, [Velocity(nm, u_bc) for nm in names], rho=rho, eta=eta, gravity=gvec,
                   model=model, convection=convection, viscosity=ViscosityLaw("series", order=3),
                   particle_element=("Lagrange", particle_degree), solver=solver,
                   quadrature_degree=quadrature_degree)
    ex = {
        "eps": fem.Expression(ms.eps, s.E.element.interpolation_points),
        "beta": fem.Expression(ms.beta, s.E.element.interpolation_points),
        "vp": fem.Expression(ms.vp, s.EV.element.interpolation_points),
        "f": fem.Expression(ms.f, s.EV.element.interpolation_points),
        "u": fem.Expression(ms.u, s.V.element.interpolation_points),
        "p": fem.Expression(ms.p, s.Q.element.interpolation_points),
    }

    def set_fields(time_value: float) -> None:
        tc.value = time_value
        s.eps.interpolate(ex["eps"])
        s.beta.interpolate(ex["beta"])
        s.vp.interpolate(ex["vp"])
        s.force.interpolate(ex["f"])
        s.fields_updated()
        u_bc.interpolate(ex["u"])

    t_setup = _time.perf_counter() - t0
    steps = 0
    t1 = _time.perf_counter()
    if not transient:
        set_fields(0.0)
        s.solve_steady()
    else:
        if dt is None or not dt > 0:
            raise ValueError(f"dt must be > 0 for a transient run, got {dt!r}")
        nsteps = int(round(t_end / dt))
        set_fields(0.0)
        u0 = fem.Function(s.V)
        u0.interpolate(ex["u"])
        p0 = fem.Function(s.Q)
        p0.interpolate(ex["p"])
        s.initialise(u=u0, p=p0, t=0.0)
        for k in range(nsteps):
            set_fields((k + 1) * dt)
            s.step(dt)
            steps += 1
    t_solve = _time.perf_counter() - t1
    tc.value = s.t if transient else 0.0
    qd = {"quadrature_degree": 8 if dim == 2 else 6}
    dxe = ufl.dx(domain=msh, metadata=qd)
    vol = 1.0

    def integral(e: Any) -> float:
        return comm.allreduce(fem.assemble_scalar(fem.form(e * dxe)), op=MPI.SUM)

    eu = s.u - ms.u
    ph_mean = integral(s.p) / vol
    pe_mean = integral(ms.p) / vol
    ep = (s.p - ph_mean) - (ms.p - pe_mean)
    out = {
        "n": n,
        "h": 1.0 / n,
        "dofs": s.num_dofs,
        "L2_u": float(np.sqrt(integral(ufl.inner(eu, eu)))),
        "H1_u": float(np.sqrt(integral(ufl.inner(ufl.grad(eu), ufl.grad(eu))))),
        "L2_p": float(np.sqrt(integral(ep * ep))),
        "steps": steps,
        "setup_time": t_setup,
        "solve_time": t_solve,
        "mass_residual": s.last_info.mass.residual if s.last_info else float("nan"),
    }
    s.destroy()
    return out
