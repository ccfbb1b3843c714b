"""A short VANS/DEM collapse (L_i/d = 12, L_z = 3d, to t√(g/H_i) = 0.6); prints its front curve as JSON."""

import json
import sys

from mpi4py import MPI

from dem.diagnostics import load_timeseries
from vansfem.runs.collapse import run_collapse
from vansfem.runs.scene import FluidParameters, GeometryParameters, OutputParameters, Scene, TimeParameters

out = sys.argv[1]
scene = Scene(name="small", geometry=GeometryParameters(column_length=12, depth=3),
              fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6),
              time=TimeParameters(end_time=0.6, fluid_step=0.02),
              output=OutputParameters(folder=out, frames=1))
summary = run_collapse(scene, progress=False, log=lambda *a, **k: None)
if MPI.COMM_WORLD.rank == 0:
    ts = load_timeseries(f"{out}/timeseries.csv")
    print(json.dumps({"X_f": ts["X_f"].tolist(), "n_ranks": summary["n_ranks"], "d": summary["si"]["d"]}))
