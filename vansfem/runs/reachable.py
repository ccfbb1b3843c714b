"""The loosest column the preparation (`dem.packing`) reaches, measured: the lower end of the admitted φ_i.

`dem.packing.prepare_column` tunes the deposition friction μ_prep ∈ [0, μ_max] and then relaxes the bed
under the run's own friction μ_p; a run friction below μ_prep compacts the deposit in that relaxation.
The loosest column it can hand over is therefore the deposit at μ_prep = μ_max (= 5, the default
options) relaxed under μ_p: `measure_loosest` builds exactly that one deposit (the same code path,
`dem.packing._deposit`, with the same grain count rule) and returns its measured φ_i.

It depends on μ_p most, on the spanwise period L_z (a short period frustrates the packing: looser) and,
by up to 0.012, on the seed, the column size and the polydispersity. `vansfem.runs.limits` holds what
``python -m vansfem.runs.reachable`` measures (docs/reliability.md gives the numbers); ``--projection``
measures the projected peak φ of prepared columns (`initial_phi_peak`) and ``--memory`` the peak RSS.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

import numpy as np

__all__ = ["GRID", "MEMORY_GRID", "PROJECTION_GRID", "initial_phi_peak", "measure_loosest", "peak_memory"]


def measure_loosest(friction: float, depth: float, length: float = 16.0, aspect_ratio: float = 0.5,
                    seed: int = 1, polydispersity: float = 0.05, max_overlap: float = 1e-3) -> dict[str, Any]:
    """φ_i of the loosest column `dem.packing.prepare_column` can return (deposit at μ_max, relax at μ_p).

    The grains are glass in water (d = 150 µm, ρ_p = 2500 kg/m³, buoyant g): φ_i is dimensionless and
    does not depend on them at a fixed max_overlap (k_n follows the column weight, as in
    `vansfem.runs.collapse.contact_model`).

    Args:
        friction: the run's contact friction μ_p, ≥ 0.
        depth: L_z/d, ≥ 3.
        length: L_i/d, ≥ 8.
        aspect_ratio: a = H_i/L_i (H_i/d ≥ 6).
        seed: the placement seed.
        polydispersity: p of the radii.
        max_overlap: δ/d under the column's weight (sets k_n).

    Returns:
        phi (measured in the region ≥ 2 d from walls, floor and surface), coordination Z, grains N and
        the wall time [s].
    """
    from dem.contact import ContactModel
    from dem.packing import DEFAULT_OPTIONS, ColumnSpec, _deposit

    d, rho_p, rho_f = 150e-6, 2500.0, 1000.0
    g = 9.81 * (1.0 - rho_f / rho_p)
    spec = ColumnSpec(aspect_ratio=aspect_ratio, length=length, depth=depth, phi=0.58, diameter=d,
                      density=rho_p, polydispersity=polydispersity, seed=seed, gravity=g)
    k_n = rho_p * 0.58 * g * spec.height * d / max_overlap
    contact = ContactModel(law="linear", stiffness_normal=k_n, restitution=0.9, friction=friction)
    opts = dict(DEFAULT_OPTIONS)
    v_mean = math.pi / 6.0 * d**3 * (1.0 + polydispersity**2)
    # prepare_column's grain count for the loosest admitted target (0.55): enough to overfill H_i
    n = int(math.ceil((0.55 - 0.02) * spec.L_i * (spec.height + opts["overfill"] * d) * spec.L_z / v_mean))
    t0 = time.perf_counter()
    state, phi, z = _deposit(spec, contact, opts["mu_max"], opts["e_prep"], n, opts, None)
    return {"friction": friction, "depth": depth, "length": length, "aspect_ratio": aspect_ratio,
            "seed": seed, "polydispersity": polydispersity, "phi": float(phi), "Z": float(z),
            "N": int(state.n),
            "wall_s": time.perf_counter() - t0}


# the grid of docs/reliability.md: the depth dependence at μ_p = 0.5, the friction dependence at
# L_z = 10 d, the quick columns of the tests, and a second seed
GRID: tuple[dict[str, Any], ...] = (
    *({"friction": 0.5, "depth": z} for z in (3.0, 5.0, 10.0, 20.0)),
    {"friction": 0.5, "depth": 3.0, "length": 12.0},
    {"friction": 0.5, "depth": 3.0, "length": 8.0, "aspect_ratio": 0.75},
    {"friction": 0.5, "depth": 10.0, "seed": 2},
    *({"friction": mu, "depth": 10.0} for mu in (0.1, 0.25, 1.0, 5.0)),
    {"friction": 0.0, "depth": 10.0},
    {"friction": 2.0, "depth": 10.0},
    *({"friction": 0.5, "depth": 5.0, "seed": s} for s in (3, 4)),
    {"friction": 0.5, "depth": 40.0},
    *({"friction": 0.5, "depth": 5.0, "polydispersity": p} for p in (0.0, 0.2)),
)


_G = "gaussian"
# (L_i/d, L_z/d) of the column -> (kernel, σ/d, Δx/d) projected (docs/reliability.md, "Projection")
PROJECTION_GRID: dict[tuple[float, float], tuple[tuple[str, float, float], ...]] = {
    (12.0, 3.0): ((_G, 1.0, 1.0), (_G, 1.0, 0.25), (_G, 1.0, 0.5), (_G, 0.25, 1.0), (_G, 0.35, 1.0),
                  (_G, 0.5, 1.0), (_G, 0.75, 1.0), (_G, 1.5, 1.0), (_G, 2.0, 1.0), (_G, 2.0, 0.5),
                  (_G, 0.5, 0.5), (_G, 0.5, 0.25), (_G, 0.35, 0.5), (_G, 0.25, 0.25), (_G, 0.75, 1.5),
                  ("cell", 1.0, 1.0), ("cell", 1.0, 1.5), ("cell", 1.0, 2.0), ("cell", 1.0, 3.0),
                  ("cell", 1.0, 4.0)),
    (16.0, 5.0): ((_G, 1.0, 0.25), (_G, 1.0, 0.5), (_G, 1.0, 1.0), (_G, 1.0, 2.0), (_G, 0.25, 1.0),
                  (_G, 0.35, 1.0), (_G, 0.5, 1.0), (_G, 0.75, 1.0), (_G, 2.0, 1.0), (_G, 0.5, 0.5),
                  (_G, 0.5, 0.25), (_G, 0.35, 0.5), (_G, 0.25, 0.25), (_G, 0.75, 1.5), (_G, 2.0, 4.0),
                  ("cell", 1.0, 1.0), ("cell", 1.0, 1.5), ("cell", 1.0, 2.0), ("cell", 1.0, 3.0),
                  ("cell", 1.0, 4.0), ("cell", 1.0, 6.0)),
    (16.0, 10.0): ((_G, 0.25, 1.0), (_G, 0.5, 1.0), (_G, 1.0, 1.0), ("cell", 1.0, 1.0), ("cell", 1.0, 2.0),
                   ("cell", 1.0, 3.0)),
}


def projection_scene(length: float, depth: float, kernel: str, width: float, cell: float) -> Any:
    """The small VANS scene (St = 0.5, r = 1.6, a = 0.5, φ_i = 0.58) with a projection setting.

    The setting is put past the scene's checks: the projection rule it measures refuses some of them.
    """
    from vansfem.runs.scene import FluidParameters, GeometryParameters, Scene

    fluid = FluidParameters(model="A", stokes=0.5, density_ratio=1.6)
    scene = Scene(name="projection", geometry=GeometryParameters(column_length=length, depth=depth),
                  fluid=fluid)
    object.__setattr__(fluid, "kernel", kernel)
    object.__setattr__(fluid, "kernel_width", width)
    object.__setattr__(fluid, "cell_size", cell)
    return scene


# (fluid model, cell size Δx/d, L_i/d, L_z/d) of the memory measurements (docs/reliability.md, "Memory")
MEMORY_GRID = (("A", 1.0, 12.0, 3.0), ("A", 0.5, 12.0, 3.0), ("A", 0.25, 12.0, 3.0),
               ("none", 1.0, 12.0, 3.0), ("none", 1.0, 16.0, 5.0), ("none", 1.0, 16.0, 10.0))


def peak_memory(model: str, cell_size: float, length: float, depth: float) -> dict[str, Any]:
    """Peak RSS of this process after one fluid step (t√(g/H_i) = 0.02) of the small scene [MB].

    Run it in a fresh process per point (``--memory`` does): the peak of a process never falls.
    """
    import resource
    import tempfile

    from vansfem.runs.collapse import run_collapse
    from vansfem.runs.scene import (
        FluidParameters,
        GeometryParameters,
        OutputParameters,
        Scene,
        TimeParameters,
        memory_estimate,
    )

    fluid = (FluidParameters(model=model, stokes=0.5, density_ratio=1.6, cell_size=cell_size)
             if model != "none" else FluidParameters())
    with tempfile.TemporaryDirectory() as out:
        scene = Scene(name="memory", geometry=GeometryParameters(column_length=length, depth=depth),
                      fluid=fluid, time=TimeParameters(end_time=0.02, fluid_step=0.02),
                      output=OutputParameters(folder=out, frames=1))
        run_collapse(scene, progress=False, log=lambda *_: None)
    est = memory_estimate(scene)
    return {"model": model, "cell_size": cell_size, "length": length, "depth": depth,
            "grains": est["grains"], "dofs": est["dofs"],
            "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(argv: list[str] | None = None) -> int:
    """Measure `GRID`, or with ``--projection`` `PROJECTION_GRID`, or with ``--memory`` `MEMORY_GRID`.

    One JSON line per point on stdout. The loosest columns take about 3 min on one core, the projections
    about 2 min (columns cached), the memory points about 3 min.
    """
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--memory"]:
        import subprocess

        for point in MEMORY_GRID:
            subprocess.run([sys.executable, "-m", "vansfem.runs.reachable", "--memory-one",
                            *map(str, point)], check=True)
        return 0
    if argv[:1] == ["--memory-one"]:
        model, cell, length, depth = argv[1], *map(float, argv[2:5])
        print(json.dumps(peak_memory(model, cell, length, depth)), flush=True)
        return 0
    if argv[:1] == ["--projection"]:
        import warnings

        warnings.simplefilter("ignore")
        for (length, depth), settings in PROJECTION_GRID.items():
            for kernel, width, cell in settings:
                out = initial_phi_peak(projection_scene(length, depth, kernel, width, cell))
                print(json.dumps({"length": length, **out}), flush=True)
        return 0
    points = GRID if not argv else tuple(GRID[int(i)] for i in argv)
    for point in points:
        print(json.dumps(measure_loosest(**point)), flush=True)
    return 0



def initial_phi_peak(scene: Any, cache: bool | str = True) -> dict[str, Any]:
    """The largest projected φ of the scene's prepared column at t = 0 (imports dolfinx).

    The mesh and the projector are built with the arguments of `vansfem.runs.collapse.FluidHalf`; the
    coupling stops a run whose projected φ exceeds 0.74 (`vansfem.coupling.step.PHI_PACKING_LIMIT`).

    Returns:
        phi_peak, its location in d from the back wall and the floor, the cell size Δx/d and N.
    """
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from meshes.collapse import collapse_box_2d
    from vansfem.coupling.projection import Projector
    from vansfem.runs.collapse import REUSE_TOLERANCE, prepare
    from vansfem.runs.scene import PHI_DENSE

    f = scene.fluid
    if f.dimension != "2d":
        raise ValueError("initial_phi_peak measures the 2D spanwise-averaged mode only")
    setup = prepare(scene, None, log=lambda *_: None, cache=cache)
    si = setup.si
    d = si.d
    tm = collapse_box_2d(MPI.COMM_SELF, si.L_x, si.L_y, f.cell_size * d)
    width = f.kernel_width * d if f.kernel == "gaussian" else None
    projector = Projector(tm.mesh, kernel=f.kernel, width=width, spanwise_depth=si.L_z, space="DG0",
                          quadrature_degree=1, reuse_tolerance=REUSE_TOLERANCE * d, phi_max=PHI_DENSE,
                          warn=False)
    st = setup.sim.state
    rep = projector.project(st.x, st.radius).report
    at = (np.asarray(rep.phi_peak_location) / d).round(2).tolist()
    return {"phi_peak": float(rep.phi_peak), "at_d": at,
            "cell_size": f.cell_size, "kernel": f.kernel, "kernel_width": f.kernel_width,
            "depth": scene.geometry.depth, "N": int(st.n), "phi_i": float(setup.column.phi)}


if __name__ == "__main__":
    raise SystemExit(main())
