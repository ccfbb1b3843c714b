"""VANS solver cost per time step vs number of unknowns: assembly and solve, MUMPS vs iterative.

The case is a representative collapse step: closed box (no slip), a dense column ε ≈ 0.42 in the
lower-left quarter with a smooth edge (width 0.05 L), β from (3.1) with ξ = 2, settling grains
⟨v⟩_p = (0, −1 cm/s) in it, gravity, water-like fluid, BDF2 with extrapolated convection.

    python benchmarks/vans_solver.py --quick                  # small sizes, 1 rank
    python benchmarks/vans_solver.py --medium --ranks 1,2     # re-launches itself under mpiexec -n 2
    mpiexec -n 2 python benchmarks/vans_solver.py --quick     # direct parallel run

Prints one JSON document on stdout: per (dim, solver, size) the median assembly and solve time per
step (steps after the first, which also sets up the factorisation/AMG hierarchy), first-step times,
Krylov iterations, dofs/s; plus, per dim, the spread of the iterative iteration counts over the
three largest sizes and the log-log slope of the iterative solve time vs dofs.

    python benchmarks/vans_solver.py --json                   # the fluid-step cost report (docs/vans.md)

``--json`` measures, on one rank, each configuration stepping in turn in one process (so that the
machine's load hits all alike): ``baseline`` = the scheme and set-up before the energy-stable
convection and the reuse (conservative "extrapolated-conservative" convection, one quadrature degree
2k + 1 for every term, a fresh factorisation / preconditioner each step); ``fresh`` = the current
forms (skew-symmetric convection, per-term quadrature degrees) with a fresh preconditioner each step;
``fresh_amf`` = ``fresh`` with MUMPS's AMF ordering (tried for the 2D collapse runs);
``reuse`` = the current forms with ``reuse_preconditioner=True`` and AMF. Cases: the demo's 2D mesh
(demos/immersed_collapse.py: 0.0072 × 0.00192 m, Δx = d = 150 µm, 5,924 dofs, DG0 fields, MUMPS,
model A, Δt_f = 2.21e-4 s, water-like fluid) with a slumping column (φ = 0.58, smooth edge of width d,
front speed 5 mm/s, settling grains, β from (3.1) ξ = 1), and the 3D closed box above with the
iterative solver at n = 8, 11, 16 (15 k, 38 k, 113 k dofs). Keys: ``demo_mesh_ms_per_step`` (mean
CPU ms per step, refactorisations included), ``dofs_per_s_3d_iterative`` (dofs / mean CPU s per step
at 113 k dofs), ``iterations_3d`` (Krylov iterations per refinement), ``iterations_3d_open_top`` (the
same column under an open top, p = 0 on y = 1 and free-slip sides, per refinement),
``demo_mesh_ms_per_step_fresh_amf`` (``fresh_amf``'s mean), ``demo_mesh_breakdown`` (each part
of the demo step timed alone: :func:`demo_breakdown`), ``load_average``. CPU time of this process is
used because the 2-core development machine is shared: wall time mostly measures the wait for a core
(both are reported). ``reuse`` keeps AMF, the ordering the 2D collapse runs had when it was measured
(docs/vans.md, "Where the demo step goes"); the collapse runs are back on MUMPS's own choice.

    python benchmarks/vans_solver.py --lu-survey              # MUMPS orderings, PETSc LU, SuperLU_dist

``--lu-survey`` factorises fresh VANS operators with each MUMPS ordering and other direct solvers
(:func:`lu_survey`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SIZES = {
    "quick": {2: [32, 64, 128], 3: [6, 9, 12]},
    "medium": {2: [32, 64, 128, 256], 3: [6, 9, 12, 16]},
    "full": {2: [32, 64, 128, 256, 333], 3: [6, 9, 12, 16]},
}


def run_case(dim: int, n: int, solver_name: str, steps: int, dt: float) -> dict:
    import dolfinx_solver  # noqa: F401
    import numpy as np
    from mpi4py import MPI

    from meshes.box import box_mesh
    from vansfem.vans.boundary import NoSlip
    from vansfem.vans.closures import drag_lacaze
    from vansfem.vans.solver import VANSSolver

    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    tm = box_mesh(comm, [n] * dim)
    rho, eta, d = 1000.0, 1e-3, 1e-3
    g = (0.0, -9.81) if dim == 2 else (0.0, -9.81, 0.0)
    names = ["left", "right", "bottom", "top", "back", "front"][: 2 * dim]
    s = VANSSolver(tm, [NoSlip(k) for k in names], rho=rho, eta=eta, gravity=g,
                   convection="extrapolated", solver=solver_name)
    t_setup = time.perf_counter() - t0

    def column(x):
        w = 0.05
        inside = 0.25 * (1 - np.tanh((x[0] - 0.5) / w)) * (1 - np.tanh((x[1] - 0.5) / w))
        return inside

    def phi(x):
        return 0.58 * column(x)

    s.initialise(eps=lambda x: 1.0 - phi(x))
    s.set_particle_fields(
        beta=lambda x: drag_lacaze(phi(x), eta, d, xi=2.0),
        vp=lambda x: np.vstack([np.zeros_like(x[0]), -0.01 * column(x)]
                               + ([np.zeros_like(x[0])] if dim == 3 else [])),
    )
    recs = []
    for _ in range(steps):
        info = s.step(dt)
        recs.append(info)
    dofs = s.num_dofs
    s.destroy()
    later = recs[1:] if len(recs) > 1 else recs
    asm = float(np.median([r.assemble_time for r in later]))
    sol = float(np.median([r.solve_time for r in later]))
    its = [int(sum(r.linear_iterations)) for r in recs]
    return {
        "dim": dim, "n": n, "solver": solver_name, "ranks": comm.size, "dofs": dofs,
        "setup_time": t_setup,
        "first_step": {"assemble": recs[0].assemble_time, "solve": recs[0].solve_time},
        "assemble_per_step": asm, "solve_per_step": sol,
        "krylov_iterations": its,
        "dofs_per_second": dofs / (asm + sol),
        "mass_residual": recs[-1].mass.residual,
    }


# ---------------------------------------------------------------------------------------------------
# --json: the fluid-step cost report
# ---------------------------------------------------------------------------------------------------
CONFIGS = {
    "baseline": {"convection": "extrapolated-conservative", "fixed_degree": True, "reuse": False,
                 "ordering": "auto"},
    "fresh": {"convection": "extrapolated", "fixed_degree": False, "reuse": False, "ordering": "auto"},
    # MUMPS's AMF ordering (tried for the 2D collapse runs, not adopted: docs/vans.md)
    "fresh_amf": {"convection": "extrapolated", "fixed_degree": False, "reuse": False, "ordering": "amf"},
    "reuse": {"convection": "extrapolated", "fixed_degree": False, "reuse": True, "ordering": "amf"},
}


def _demo_solvers(configs: list[str]):
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from meshes.collapse import collapse_box_2d
    from vansfem.vans import petsc_options
    from vansfem.vans.boundary import NoSlip, Pressure
    from vansfem.vans.closures import ViscosityLaw
    from vansfem.vans.solver import VANSSolver

    tm = collapse_box_2d(MPI.COMM_WORLD, 0.0072, 0.00192, 1.5e-4)
    out = {}
    for name in configs:
        c = CONFIGS[name]
        # the collapse runner's options: MUMPS with 100 % extra workspace (and its ordering)
        options = {**petsc_options.mumps(ordering=c["ordering"]), "mat_mumps_icntl_14": 100}
        out[name] = VANSSolver(
            tm, [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)],
            rho=976.5625, eta=8.8226e-4, gravity=(0.0, -9.81), model="A", convection=c["convection"],
            viscosity=ViscosityLaw("series", order=1), particle_element=("DG", 0), solver=options,
            quadrature_degree=5 if c["fixed_degree"] else None, reuse_preconditioner=c["reuse"])
    return out


def run_demo(steps: int, configs: list[str]) -> dict:
    """The demo mesh: all configurations step in turn; per-step CPU and wall times."""
    import numpy as np

    from vansfem.vans.closures import drag_lacaze

    d, dt, eta = 1.5e-4, 2.212e-4, 8.8226e-4
    solvers = _demo_solvers(configs)
    mid = next(iter(solvers.values())).E.tabulate_dof_coordinates().T

    def phi(t):
        S = lambda z: 0.5 * (1 + np.tanh(z))  # noqa: E731
        return 0.58 * S((16 * d + 0.005 * t - mid[0]) / d) * S((8 * d - 0.0025 * t - mid[1]) / d)

    def fields(s, t, vx):
        ph = phi(t)
        s.eps.x.array[:] = 1 - ph
        s.beta.x.array[:] = drag_lacaze(np.clip(ph, 1e-9, None), eta, d, xi=1.0)
        vp = np.zeros((ph.size, 2))
        vp[:, 0], vp[:, 1] = vx * ph / 0.58, -0.5 * vx * ph / 0.58
        s.vp.x.array[:] = vp.ravel()
        s.fields_updated(eps=True, beta=True, vp=True, force=False)

    for s in solvers.values():           # the coupling's start: the steady state with grains at rest
        fields(s, 0.0, 0.0)
        s.initialise(eps=s.eps)
        s.solve_steady()
        s.initialise(u=s.u, eps=s.eps, p=s.p)
    rec = {k: {"cpu": [], "wall": [], "asm": [], "sol": [], "its": []} for k in solvers}
    warm = 3
    for k in range(warm + steps):
        for name, s in solvers.items():
            fields(s, (k + 1) * dt, 0.02)
            c0, w0 = time.process_time(), time.perf_counter()
            info = s.step(dt)
            c1, w1 = time.process_time(), time.perf_counter()
            if k >= warm:
                r = rec[name]
                r["cpu"].append(c1 - c0)
                r["wall"].append(w1 - w0)
                r["asm"].append(info.assemble_time)
                r["sol"].append(info.solve_time)
                r["its"].append(int(sum(info.linear_iterations)))
    out = {}
    ref = solvers[configs[0]].u.x.array
    for name, s in solvers.items():
        r = rec[name]
        out[name] = {
            "dofs": s.num_dofs, "steps": steps,
            "cpu_ms_mean": 1e3 * float(np.mean(r["cpu"])), "cpu_ms_median": 1e3 * float(np.median(r["cpu"])),
            "cpu_ms_min": 1e3 * float(np.min(r["cpu"])), "wall_ms_median": 1e3 * float(np.median(r["wall"])),
            "assembly_wall_ms_median": 1e3 * float(np.median(r["asm"])),
            "solve_wall_ms_median": 1e3 * float(np.median(r["sol"])),
            "krylov_iterations": r["its"], "preconditioner_setups": s.n_preconditioner_setups,
            "max_u": float(np.max(np.abs(s.u.x.array))),
            "max_u_difference_to_first_config": float(np.max(np.abs(s.u.x.array - ref))),
        }
        s.destroy()
    return out


_SURVEY = itertools.count()


def demo_breakdown(repeats: int = 30) -> dict:
    """Where the demo mesh's step goes: each part timed alone (median CPU ms over ``repeats`` calls).

    One solver of the collapse runner's set-up (``fresh``: MUMPS, its automatic ordering), after
    5 steps of the slumping column of :func:`run_demo`: the residual vector and the matrix assembly
    (the blocked PETSc matrix, and the velocity block's kernel alone into a dolfinx CSR matrix, which
    shows what the PETSc insertion adds), with the FFCx default C flags and with ``-O3 -march=native``;
    MUMPS's numerical factorisation + one solve and a triangular solve alone, and the factorisation
    flops (RINFOG(3)) and factor entries (INFOG(20)) per fill-reducing ordering on the same matrix.
    """
    import numpy as np
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fpetsc
    from petsc4py import PETSc

    from vansfem.vans import petsc_options
    from vansfem.vans.closures import drag_lacaze

    s = _demo_solvers(["fresh"])["fresh"]
    d, dt, eta = 1.5e-4, 2.212e-4, 8.8226e-4
    mid = s.E.tabulate_dof_coordinates().T
    ph = 0.58 * 0.25 * (1 + np.tanh((16 * d - mid[0]) / d)) * (1 + np.tanh((8 * d - mid[1]) / d))
    s.eps.x.array[:] = 1 - ph
    s.beta.x.array[:] = drag_lacaze(np.clip(ph, 1e-9, None), eta, d, xi=1.0)
    s.fields_updated(eps=True, beta=True, vp=False, force=False)
    s.initialise(eps=s.eps)
    for _ in range(5):
        s.step(dt)

    def cpu_ms(f):
        f()
        ts = []
        for _ in range(repeats):
            t0 = time.process_time()
            f()
            ts.append(time.process_time() - t0)
        return 1e3 * float(np.median(ts))

    A = s.A

    def matrix(form):
        return lambda: (A.zeroEntries(), fpetsc.assemble_matrix(A, form, bcs=s.bcs), A.assemble())

    W = ufl.MixedFunctionSpace(s.V, s.Q)
    du, dp = ufl.TrialFunctions(W)
    J = ufl.derivative(s._F_ufl, s.u, du) + ufl.derivative(s._F_ufl, s.p, dp)
    native = {"cffi_extra_compile_args": ["-O3", "-g0", "-march=native"]}
    J_native = fem.form(ufl.extract_blocks(J), jit_options=native)
    csr = fem.create_matrix(s.J_form[0][0])

    def kernel_uu():
        csr.data[:] = 0.0
        fem.assemble_matrix(csr, s.J_form[0][0])

    blocks = [(f, fpetsc.create_matrix(f)) for row in s.J_form for f in row if f is not None]

    def separately(which):
        for f, M in which:
            M.zeroEntries()
            fpetsc.assemble_matrix(M, f)
            M.assemble()

    out = {"dofs": s.num_dofs, "cells": s.mesh.topology.index_map(2).size_local,
           "residual_vector_ms": cpu_ms(lambda: fpetsc.assemble_vector(s.b, s.F_form)),
           "matrix_ms": cpu_ms(matrix(s.J_form)),
           "blocks_into_separate_petsc_matrices_ms": cpu_ms(lambda: separately(blocks)),
           "velocity_block_into_its_petsc_matrix_ms": cpu_ms(lambda: separately(blocks[:1])),
           "matrix_ms_O3_march_native": cpu_ms(matrix(J_native)),
           "velocity_block_kernel_into_csr_ms": cpu_ms(kernel_uu)}
    values = []
    for form in (s.J_form, J_native):
        matrix(form)()
        values.append(A.getValuesCSR()[2].copy())
    out["matrix_O3_march_native_bit_identical"] = bool(np.array_equal(*values))
    s._assemble_operators()
    b, x = s.b, s.dx_vec.duplicate()
    orderings = {}
    for name in ("auto", "amf", "amd", "pord"):
        ksp = PETSc.KSP().create(s.comm)
        pre = f"breakdown_{name}_"
        opts = PETSc.Options()
        for k, v in {**petsc_options.mumps(ordering=name), "mat_mumps_icntl_14": 100}.items():
            opts[pre + k] = "" if v is None else v
        ksp.setOptionsPrefix(pre)
        ksp.setOperators(A)
        ksp.setFromOptions()
        ksp.solve(b, x)
        row = A.getOwnershipRange()[0]

        def factor_and_solve(ksp=ksp, row=row):
            A.setValue(row, row, 0.0, addv=True)   # the same values, a new matrix state:
            A.assemble()                           # the next solve refactorises
            ksp.solve(b, x)

        F = ksp.getPC().getFactorMatrix()
        orderings[name] = {"factorise_and_solve_ms": cpu_ms(factor_and_solve),
                           "triangular_solve_ms": cpu_ms(lambda ksp=ksp: ksp.solve(b, x)),
                           "factorisation_flops": float(F.getMumpsRinfog(3)),
                           "factor_entries": int(F.getMumpsInfog(20))}
        ksp.destroy()
        for k in list(opts.getAll()):
            if k.startswith(pre):
                opts.delValue(k)
    out["mumps"] = orderings
    for _, M in blocks:
        M.destroy()
    s.destroy()
    return out


def _fresh_operator(tm: Any, walls: tuple[str, ...]) -> Any:
    """A VANSSolver on ``tm`` (no slip on ``walls``, ε = 0.8, β = 10) with its operator assembled."""
    from vansfem.vans.boundary import NoSlip
    from vansfem.vans.solver import VANSSolver

    s = VANSSolver(tm, [NoSlip(k) for k in walls], rho=1000.0, eta=1e-3)
    s.set_particle_fields(eps=0.8, beta=10.0)
    s._set_time_coefficients(1e-3)
    s._assemble_residual()
    s._assemble_operators()
    return s


def _factorise(A: Any, b: Any, options: dict, repeats: int = 3) -> dict:
    """Factorise A with ``options`` (a direct solver) ``repeats`` times: min CPU ms, MUMPS's counts."""
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(A.getComm())
    pre = f"survey{next(_SURVEY)}_"
    opts = PETSc.Options()
    for k, v in options.items():
        opts[pre + k] = "" if v is None else v
    ksp.setOptionsPrefix(pre)
    ksp.setOperators(A)
    ksp.setFromOptions()
    x = b.duplicate()
    row = A.getOwnershipRange()[0]
    ts = []
    try:
        for _ in range(repeats + 1):
            A.setValue(row, row, 0.0, addv=True)    # the same values, a new state: a refactorisation
            A.assemble()
            t0 = time.process_time()
            ksp.solve(b, x)
            ts.append(time.process_time() - t0)
        out = {"factorise_and_solve_ms": 1e3 * min(ts[1:])}
        if options.get("pc_factor_mat_solver_type") == "mumps":
            F = ksp.getPC().getFactorMatrix()
            out.update(factorisation_flops=float(F.getMumpsRinfog(3)),
                       factor_entries=int(F.getMumpsInfog(20)))
    except PETSc.Error as e:
        out = {"failed": f"PETSc error {e.ierr}"}
    ksp.destroy()
    return out


def lu_survey() -> dict:
    """Direct solvers on fresh VANS operators (docs/vans.md, "Where the demo step goes").

    MUMPS's orderings (ICNTL(7)) on the demo mesh, the same box at Δx = d/2, the 2D unit box n = 64 and
    the 3D box n = 8; on the demo mesh also MUMPS's workspace/scaling/pivoting options, PETSc's own LU
    (nested dissection with a nonzero shift for the zero pressure diagonal) and SuperLU_dist; and the
    number of symbolic and numerical factorisations PETSc does in 10 steps of one demo solver.
    """
    from mpi4py import MPI
    from petsc4py import PETSc

    from meshes.box import box_mesh
    from meshes.collapse import collapse_box_2d
    from vansfem.vans import petsc_options

    base = {**petsc_options.mumps(), "mat_mumps_icntl_14": 100}
    cases = {"demo mesh": (collapse_box_2d(MPI.COMM_WORLD, 0.0072, 0.00192, 1.5e-4),
                           ("left", "right", "bottom")),
             "demo box at dx = d/2": (collapse_box_2d(MPI.COMM_WORLD, 0.0072, 0.00192, 0.75e-4),
                                      ("left", "right", "bottom")),
             "2D box n = 64": (box_mesh(MPI.COMM_WORLD, [64, 64]), ("left", "right", "bottom", "top")),
             "3D box n = 8": (box_mesh(MPI.COMM_WORLD, [8, 8, 8]),
                              ("left", "right", "bottom", "top", "back", "front"))}
    out: dict = {}
    for label, (tm, walls) in cases.items():
        s = _fresh_operator(tm, walls)
        row = {"dofs": s.num_dofs}
        for name in ("auto", "amf", "amd", "pord", "metis"):
            row[f"mumps_{name}"] = _factorise(s.A, s.b, {**petsc_options.mumps(ordering=name),
                                                         "mat_mumps_icntl_14": 100})
        if label == "demo mesh":
            variants = (("icntl_14=20", {"mat_mumps_icntl_14": 20}), ("no scaling", {"mat_mumps_icntl_8": 0}),
                        ("icntl_6=0", {"mat_mumps_icntl_6": 0}),
                        ("no null-pivot detection", {"mat_mumps_icntl_24": 0}))
            for name, extra in variants:
                row[f"mumps_auto_{name}"] = _factorise(s.A, s.b, {**base, **extra})
            row["petsc_lu_nd_shift"] = _factorise(s.A, s.b, {
                "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "petsc",
                "pc_factor_mat_ordering_type": "nd", "pc_factor_shift_type": "nonzero"})
            row["superlu_dist"] = _factorise(s.A, s.b, petsc_options.superlu_dist())
        out[label] = row
        s.destroy()
    PETSc.Log.begin()
    sym, num = PETSc.Log.Event("MatLUFactorSym"), PETSc.Log.Event("MatLUFactorNum")
    c0 = (sym.getPerfInfo()["count"], num.getPerfInfo()["count"])
    demo = run_demo(10, ["fresh"])
    out["factorisations_in_10_demo_steps"] = {
        "symbolic": sym.getPerfInfo()["count"] - c0[0], "numerical": num.getPerfInfo()["count"] - c0[1],
        "steps_including_warm_up_and_steady_start": demo["fresh"]["preconditioner_setups"]}
    return out


def _moving_column(x: Any, t: float) -> Any:
    """φ/0.58 of the 3D cases' column (run_case's column), its edge moving 0.01 m per 1 ms step."""
    import numpy as np

    w = 0.05
    return 0.25 * (1 - np.tanh((x[0] - 0.5 - 10.0 * t) / w)) * (1 - np.tanh((x[1] - 0.5) / w))


def _set_column_fields(s: Any, t: float, eta: float, d: float) -> None:
    """ε = 1 − φ, β of (3.1) with ξ = 2, and ⟨v⟩ = −0.01 m/s φ/0.58 ŷ of the moving column at time t."""
    import numpy as np

    from vansfem.vans.closures import drag_lacaze

    s.set_particle_fields(
        eps=lambda x: 1.0 - 0.58 * _moving_column(x, t),
        beta=lambda x: drag_lacaze(0.58 * _moving_column(x, t), eta, d, xi=2.0),
        vp=lambda x: np.vstack([np.zeros_like(x[0]), -0.01 * _moving_column(x, t), np.zeros_like(x[0])]))


def run_3d(n: int, steps: int, configs: list[str]) -> dict:
    """The 3D closed box of run_case with the iterative solver; configurations step in turn."""
    import numpy as np
    from mpi4py import MPI

    from meshes.box import box_mesh
    from vansfem.vans.boundary import NoSlip
    from vansfem.vans.solver import VANSSolver

    tm = box_mesh(MPI.COMM_WORLD, [n] * 3)
    eta, d, dt = 1e-3, 1e-3, 1e-3
    solvers = {}
    for name in configs:
        c = CONFIGS[name]
        solvers[name] = VANSSolver(
            tm, [NoSlip(k) for k in ("left", "right", "bottom", "top", "back", "front")], rho=1000.0,
            eta=eta, gravity=(0.0, -9.81, 0.0), convection=c["convection"], solver="iterative",
            quadrature_degree=5 if c["fixed_degree"] else None, reuse_preconditioner=c["reuse"])

    for s in solvers.values():
        s.initialise(eps=lambda x: 1.0 - 0.58 * _moving_column(x, 0.0))
    rec = {k: {"cpu": [], "wall": [], "its": []} for k in solvers}
    for k in range(steps):
        t = (k + 1) * dt
        for name, s in solvers.items():
            _set_column_fields(s, t, eta, d)
            c0, w0 = time.process_time(), time.perf_counter()
            info = s.step(dt)
            rec[name]["cpu"].append(time.process_time() - c0)
            rec[name]["wall"].append(time.perf_counter() - w0)
            rec[name]["its"].append(int(sum(info.linear_iterations)))
    out = {}
    for name, s in solvers.items():
        r = rec[name]
        later = slice(1, None)          # the first step also builds the AMG hierarchy (in every config)
        cpu = float(np.mean(r["cpu"][later]))
        out[name] = {"n": n, "dofs": s.num_dofs, "cpu_s_per_step_mean": cpu,
                     "wall_s_per_step_median": float(np.median(r["wall"][later])),
                     "first_step_cpu_s": r["cpu"][0], "krylov_iterations": r["its"],
                     "preconditioner_setups": s.n_preconditioner_setups, "dofs_per_cpu_s": s.num_dofs / cpu}
        s.destroy()
    return out


def run_3d_open(n: int, steps: int = 3) -> dict:
    """The 3D column of run_3d under an open top (p = 0 on y = 1, free slip on the sides): iterations."""
    import numpy as np
    from mpi4py import MPI

    from meshes.box import box_mesh
    from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure
    from vansfem.vans.solver import VANSSolver

    tm = box_mesh(MPI.COMM_WORLD, [n] * 3)
    eta, d, dt = 1e-3, 1e-3, 1e-3
    bcs = [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), Pressure("top", 0.0), FreeSlip("back"),
           FreeSlip("front")]
    s = VANSSolver(tm, bcs, rho=1000.0, eta=eta, gravity=(0.0, -9.81, 0.0), solver="iterative")

    s.initialise(eps=lambda x: 1.0 - 0.58 * _moving_column(x, 0.0))
    its, cpu = [], []
    for k in range(steps):
        t = (k + 1) * dt
        _set_column_fields(s, t, eta, d)
        c0 = time.process_time()
        its.append(int(sum(s.step(dt).linear_iterations)))
        cpu.append(time.process_time() - c0)
    out = {"n": n, "dofs": s.num_dofs, "krylov_iterations": its,
           "dofs_per_cpu_s": s.num_dofs / float(np.mean(cpu[1:] or cpu))}
    s.destroy()
    return out


def fieldsplit_diagnostic(n: int, steps: int = 3) -> dict:
    """Krylov iterations of the 3D case with exact solves in place of each approximate block."""
    from mpi4py import MPI

    from meshes.box import box_mesh
    from vansfem.vans import petsc_options
    from vansfem.vans.boundary import NoSlip
    from vansfem.vans.solver import VANSSolver

    lu = {"pc_factor_mat_solver_type": "mumps"}
    variants = {
        "iterative": {},
        "velocity block exact (LU)": {"fieldsplit_u_pc_type": "lu",
                                      **{f"fieldsplit_u_{k}": v for k, v in lu.items()}},
        "pressure Laplacian exact (LU)": {"fieldsplit_p_lap_pc_type": "lu",
                                          **{f"fieldsplit_p_lap_{k}": v for k, v in lu.items()}},
    }
    tm = box_mesh(MPI.COMM_WORLD, [n] * 3)
    eta, d, dt = 1e-3, 1e-3, 1e-3

    out = {}
    for name, extra in variants.items():
        s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top", "back", "front")],
                       rho=1000.0, eta=eta, gravity=(0.0, -9.81, 0.0),
                       solver={**petsc_options.named("iterative"), **extra})
        s.initialise(eps=lambda x: 1.0 - 0.58 * _moving_column(x, 0.0))
        its = []
        for k in range(steps):
            t = (k + 1) * dt
            _set_column_fields(s, t, eta, d)
            its.append(int(sum(s.step(dt).linear_iterations)))
        out[name] = {"dofs": s.num_dofs, "krylov_iterations": its}
        s.destroy()
    return out


def issue_report(demo_steps: int, steps_3d: int, sizes_3d: list[int], baseline_3d: bool,
                 with_3d: bool = True) -> dict:
    import numpy as np

    load0 = os.getloadavg()[0]
    demo = run_demo(demo_steps, list(CONFIGS))
    breakdown = demo_breakdown()
    if not with_3d:
        return {"demo_mesh_ms_per_step": demo["reuse"]["cpu_ms_mean"],
                "demo_mesh_ms_per_step_fresh_amf": demo["fresh_amf"]["cpu_ms_mean"],
                "demo_mesh": demo, "demo_mesh_breakdown": breakdown,
                "load_average": [load0, os.getloadavg()[0]]}
    big = run_3d(sizes_3d[-1], steps_3d, (["baseline"] if baseline_3d else []) + ["fresh", "reuse"])
    # the open top (the collapse's boundary): iterations over three refinements, BDF2 steps
    opened = [run_3d_open(n) for n in sizes_3d]
    its_open = [float(np.median(r["krylov_iterations"][1:])) for r in opened]
    mean_open = float(np.mean(its_open))
    rows = [run_3d(n, 3, ["fresh"])["fresh"] for n in sizes_3d[:-1]] + [big["fresh"]]
    # Krylov iterations of the BDF2 steps (the first step is the BDF1 start) with a fresh set-up
    its = [float(np.median(r["krylov_iterations"][1:])) for r in rows]
    mean = float(np.mean(its))
    return {
        "demo_mesh_ms_per_step": demo["reuse"]["cpu_ms_mean"],
        "demo_mesh_ms_per_step_fresh_amf": demo["fresh_amf"]["cpu_ms_mean"],
        "demo_mesh_dofs": demo["reuse"]["dofs"],
        "demo_mesh": demo,
        "demo_mesh_breakdown": breakdown,
        "dofs_per_s_3d_iterative": big["reuse"]["dofs_per_cpu_s"],
        "dofs_3d": big["reuse"]["dofs"],
        "3d_iterative": big,
        "iterations_3d": {"n": sizes_3d, "dofs": [r["dofs"] for r in rows],
                          "fresh_bdf2_iterations": its,
                          "spread_percent": 100.0 * max(abs(i - mean) for i in its) / mean,
                          "flat_within_20pct": all(abs(i - mean) <= 0.2 * mean for i in its),
                          "reuse_iterations_largest": big["reuse"]["krylov_iterations"]},
        "iterations_3d_open_top": {"n": sizes_3d, "dofs": [r["dofs"] for r in opened],
                                   "krylov_iterations": [r["krylov_iterations"] for r in opened],
                                   "bdf2_iterations": its_open,
                                   "spread_percent": 100.0 * max(abs(i - mean_open) for i in its_open)
                                   / mean_open,
                                   "flat_within_20pct": all(abs(i - mean_open) <= 0.2 * mean_open
                                                            for i in its_open),
                                   "dofs_per_cpu_s": [r["dofs_per_cpu_s"] for r in opened]},
        "load_average": [load0, os.getloadavg()[0]],
        "bars": {"demo_mesh_ms_per_step_le": 8.0, "dofs_per_s_3d_iterative_ge": 5e4},
    }


def summarise(results: list[dict]) -> dict:
    import numpy as np

    out: dict = {}
    for dim in sorted({r["dim"] for r in results}):
        for ranks in sorted({r["ranks"] for r in results}):
            it = sorted((r for r in results if r["dim"] == dim and r["solver"] == "iterative"
                         and r["ranks"] == ranks), key=lambda r: r["dofs"])
            if len(it) < 2:
                continue
            last = it[-3:]
            its = [float(np.median(r["krylov_iterations"][1:] or r["krylov_iterations"])) for r in last]
            mean = float(np.mean(its))
            slope = float(np.polyfit(np.log([r["dofs"] for r in it]),
                                     np.log([r["solve_per_step"] for r in it]), 1)[0])
            out[f"{dim}d_{ranks}rank"] = {
                "iterations_last3": its,
                "iteration_spread_percent": 100.0 * max(abs(i - mean) for i in its) / mean,
                "iterative_solve_time_slope": slope,
                "bar_iterations_within_20pct": all(abs(i - mean) <= 0.2 * mean for i in its),
                "bar_slope_le_1.15": slope <= 1.15,
            }
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_const", const="quick", dest="size")
    size.add_argument("--medium", action="store_const", const="medium", dest="size")
    size.add_argument("--full", action="store_const", const="full", dest="size")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--solvers", default="mumps,iterative")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--ranks", default=None, help="e.g. 1,2: re-launch under mpiexec per rank count")
    ap.add_argument("--sizes2", default=None, help="override 2D n list, e.g. 32,64")
    ap.add_argument("--sizes3", default=None, help="override 3D n list")
    ap.add_argument("--json", action="store_true", help="the fluid-step cost report (see the docstring)")
    ap.add_argument("--demo-steps", type=int, default=60, help="--json: steps on the demo mesh")
    ap.add_argument("--steps-3d", type=int, default=4, help="--json: steps of the 3D case at 113 k dofs")
    ap.add_argument("--no-baseline-3d", action="store_true", help="--json: skip the 3D baseline (slow)")
    ap.add_argument("--no-3d", action="store_true", help="--json: the demo mesh only")
    ap.add_argument("--lu-survey", action="store_true", help="direct solvers and MUMPS orderings (lu_survey)")
    ap.add_argument("--fieldsplit-diagnostic", type=int, default=None, metavar="N",
                    help="3D box n = N: iterations with exact velocity / pressure-Laplacian solves")
    args = ap.parse_args(argv)
    if args.lu_survey:
        print(json.dumps(lu_survey(), indent=1))
        return
    if args.fieldsplit_diagnostic:
        print(json.dumps(fieldsplit_diagnostic(args.fieldsplit_diagnostic), indent=1))
        return
    if args.json:
        sizes = [int(k) for k in args.sizes3.split(",")] if args.sizes3 else [8, 11, 16]
        rep = issue_report(args.demo_steps, args.steps_3d, sizes, not args.no_baseline_3d, not args.no_3d)
        print(json.dumps(rep, indent=1))
        return
    level = args.size or "quick"
    if args.ranks:
        results = []
        for nr in [int(k) for k in args.ranks.split(",")]:
            cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(nr), sys.executable, __file__,
                   f"--{level}", "--dims", args.dims, "--solvers", args.solvers,
                   "--steps", str(args.steps), "--dt", str(args.dt)]
            if args.sizes2:
                cmd += ["--sizes2", args.sizes2]
            if args.sizes3:
                cmd += ["--sizes3", args.sizes3]
            env = dict(os.environ, OMP_NUM_THREADS="1")
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            results += json.loads(proc.stdout)["results"]
        print(json.dumps({"level": level, "results": results, "summary": summarise(results)},
                         indent=1))
        return
    from mpi4py import MPI

    sizes = {d: list(v) for d, v in SIZES[level].items()}
    if args.sizes2:
        sizes[2] = [int(k) for k in args.sizes2.split(",")]
    if args.sizes3:
        sizes[3] = [int(k) for k in args.sizes3.split(",")]
    results = []
    for dim in [int(k) for k in args.dims.split(",")]:
        for solver_name in args.solvers.split(","):
            for n in sizes[dim]:
                r = run_case(dim, n, solver_name, args.steps, args.dt)
                results.append(r)
                if MPI.COMM_WORLD.rank == 0:
                    print(f"# {dim}D n={n} {solver_name}: {r['dofs']} dofs, asm {r['assemble_per_step']:.3f}"
                          f" s, solve {r['solve_per_step']:.3f} s, its {r['krylov_iterations']}",
                          file=sys.stderr, flush=True)
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps({"level": level, "results": results, "summary": summarise(results)},
                         indent=1))


if __name__ == "__main__":
    main()
