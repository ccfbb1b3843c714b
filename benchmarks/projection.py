"""Cost of the particle ↔ mesh projection (vansfem.coupling.projection), printed as JSON.

For each mesh (2D spanwise-averaged and 3D, Δx = d) and particle count N (a random suspension at
φ ≈ 0.3–0.6, σ = d) it times, best of `--repeat` after a warm-up (numba compiled and cached):

- project: `Projector.project` with velocities and drag coefficients (φ, n, ⟨v⟩_p, B, B_v), per
  kernel (gaussian with quadrature degree 2 and 1, cell) and space (DG0, P1);
- kernel_average: the transpose (ũ_i of a P2 velocity);
- locate: `CellLocator.update` after a move of 0.01 d (cached cells kept) and from scratch;
- interpolate: u (P2 vector), ∇p (P1), ε (DG0) at the particles with the numba kernels (with the
  cached-cell update), and u and ε alone on fixed cells, against dolfinx's `Function.eval` on the
  same cells (u and ε; eval gives no gradient).

Rates are particle-steps per second (N / time of one call), to compare with the DEM's ~5e6.
Usage: python benchmarks/projection.py [--quick] [--repeat 3] [--out results.json]
Times are CPU seconds of this process (best of the repeats): on a shared machine the wall time mostly
measures the wait for a core. They stay noisy (caches and cores are shared).
"""

import argparse
import json
import platform
import time

import dolfinx_solver  # noqa: F401
import numpy as np
import ufl  # noqa: F401
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.coupling.projection import CellLocator, ParticleInterpolator, Projector

COMM = MPI.COMM_WORLD
D = 1.0
# (kernel, space, quadrature degree of the Gaussian weights)
CONFIGS = [
    ("gaussian", "DG0", 2),
    ("gaussian", "P1", 2),
    ("gaussian", "DG0", 1),
    ("gaussian", "P1", 1),
    ("cell", "DG0", None),
    ("cell", "P1", None),
]


def best(fn, repeat):
    """Best CPU time (process_time) of `repeat` calls after a warm-up [s].

    CPU time, not wall time: on a machine shared with other jobs the wall time mostly measures the
    wait for a core.
    """
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return min(ts)


def suspension(n, box, rng):
    x = rng.uniform(0.0, 1.0, (n, 3)) * box
    return x, np.full(n, 0.5 * D), rng.normal(size=(n, 3)), rng.uniform(1.0, 2.0, n)


def case(name, m, box, depth, counts, repeat, rng):
    gdim = m.geometry.dim
    ncells = COMM.allreduce(m.topology.index_map(gdim).size_local)
    V2 = fem.functionspace(m, ("Lagrange", 2, (gdim,)))
    Q1 = fem.functionspace(m, ("Lagrange", 1))
    E0 = fem.functionspace(m, ("DG", 0))
    u = fem.Function(V2)
    u.interpolate(lambda X: np.stack([np.sin(X[0]), np.cos(X[1]), X[0] * 0.1][:gdim]))
    p = fem.Function(Q1)
    p.interpolate(lambda X: X[0] * X[1])
    eps = fem.Function(E0)
    eps.x.array[:] = 0.6
    out = []
    for n in counts:
        row = measure(m, box, depth, n, repeat, rng, u, p, eps)
        row.update(case=name, cells=ncells)
        out.append(row)
        if COMM.rank == 0:
            g = row["project"]["gaussian_DG0_q2"]["particle_steps_per_s"]
            ip = row["interpolate"]
            print(
                f"# {name} cells={ncells} N={n}: gaussian DG0 {g:.3g}/s, interp "
                f"{ip['numba_u_gradp_eps_particle_steps_per_s']:.3g}/s, "
                f"eval/numba {ip['dolfinx_eval_over_numba']:.2f}",
                flush=True,
            )
    return out


def measure(m, box, depth, n, repeat, rng, u, p, eps):
    gdim = m.geometry.dim
    x, r, v, beta = suspension(n, box, rng)
    row = {"n_particles": n, "project": {}, "kernel_average": {}}
    for kernel, space, qd in CONFIGS:
        kw = {"width": D, "quadrature_degree": qd} if kernel == "gaussian" else {}
        P = Projector(m, kernel=kernel, spanwise_depth=depth, space=space, **kw)
        key = f"{kernel}_{space}" + (f"_q{qd}" if qd else "")
        t = best(lambda P=P: P.project(x, r, v=v, drag_coefficient=beta), repeat)
        row["project"][key] = {"s": t, "particle_steps_per_s": n / t}
        ta = best(lambda P=P: P.kernel_average(u), repeat)
        row["kernel_average"][key] = {"s": ta, "particle_steps_per_s": n / ta}
    loc = CellLocator(m)
    loc.update(x)
    xs = [np.clip(x + 0.01 * D * rng.normal(size=x.shape), 0, box), x]
    k = [0]

    def small_move():
        k[0] ^= 1
        loc.update(xs[k[0]])

    def scratch():
        loc.cells[:] = -1
        loc.update(x)

    t_cached = best(small_move, repeat)
    t_scratch = best(scratch, repeat)
    row["locate"] = {
        "cached_s": t_cached,
        "cached_particle_steps_per_s": n / t_cached,
        "scratch_s": t_scratch,
        "scratch_particle_steps_per_s": n / t_scratch,
    }
    ip = ParticleInterpolator(m, locator=loc)
    loc.update(x)
    t_numba = best(lambda: ip.evaluate(x, u=u, p=p, eps=eps), repeat)
    t_numba_ue = best(lambda: ip.interpolate(x, [u, eps], update_cells=False), repeat)
    own = np.flatnonzero(loc.owned)
    pts = np.zeros((own.size, 3))
    pts[:, :gdim] = x[own, :gdim]
    cells = loc.cells[own].astype(np.int32)
    t_eval = best(lambda: (u.eval(pts, cells), eps.eval(pts, cells)), repeat)
    row["interpolate"] = {
        "numba_u_gradp_eps_s": t_numba,
        "numba_u_gradp_eps_particle_steps_per_s": n / t_numba,
        "numba_u_eps_s": t_numba_ue,
        "dolfinx_eval_u_eps_s": t_eval,
        "dolfinx_eval_over_numba": t_eval / t_numba_ue,
    }
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="also write the JSON here")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    counts2 = [1000, 10000] if a.quick else [1000, 10000, 100000]
    counts3 = [1000, 10000] if a.quick else [1000, 10000, 100000]
    rows = []
    # 2D spanwise-averaged, Δx = Δy = d, L_z = 40 d (the seed's VANS/DEM set-up)
    L = (64.0, 32.0)
    for ct in (mesh.CellType.triangle, mesh.CellType.quadrilateral):
        m2 = mesh.create_rectangle(COMM, [[0, 0], list(L)], [64, 32], ct)
        rows += case(f"2d_{ct.name}_dx=d", m2, [*L, 40.0], 40.0, counts2, a.repeat, rng)
    # 3D, Δx = Δy = d, Δz = 10 d (the seed's 3D VANS cells), tetrahedra and hexahedra
    box = [32.0, 16.0, 40.0]
    for ct in (mesh.CellType.tetrahedron, mesh.CellType.hexahedron):
        m3 = mesh.create_box(COMM, [[0, 0, 0], box], [32, 16, 4], ct)
        rows += case(f"3d_{ct.name}_dx=d_dz=10d", m3, box, None, counts3, a.repeat, rng)
    # 3D isotropic Δx = d: the most cells per Gaussian support (6 tets per d³)
    box = [24.0, 16.0, 16.0]
    m3 = mesh.create_box(COMM, [[0, 0, 0], box], [24, 16, 16], mesh.CellType.tetrahedron)
    rows += case("3d_tetrahedron_dx=d", m3, box, None, [1000, 10000], a.repeat, rng)
    res = {
        "benchmark": "projection",
        "ranks": COMM.size,
        "machine": platform.processor() or platform.machine(),
        "width_sigma": D,
        "cutoff": 3.0,
        "rows": rows,
        "note": "CPU time (process_time), best of repeats, one rank; shared machine: noisy",
    }
    if COMM.rank == 0:
        text = json.dumps(res, indent=1)
        print(text)
        if a.out:
            with open(a.out, "w") as fh:
                fh.write(text)


if __name__ == "__main__":
    main()
