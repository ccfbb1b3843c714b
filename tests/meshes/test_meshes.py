"""gmsh/built-in mesh builders: cell counts, named facet groups, lengths and areas, cache, 2 ranks."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from mpi4py import MPI  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from meshes.collapse import collapse_box_2d, collapse_box_3d  # noqa: E402
from meshes.dfg import DFG_GEOMETRY, dfg_channel  # noqa: E402

COMM = MPI.COMM_WORLD


def measure(tm, tag=None):
    msh = tm.mesh
    if tag is None:
        form = fem.form(fem.Constant(msh, 1.0) * ufl.dx(domain=msh))
    else:
        ds = ufl.Measure("ds", domain=msh, subdomain_data=tm.facet_tags)
        form = fem.form(fem.Constant(msh, 1.0) * ds(tm.tag(tag)))
    return COMM.allreduce(fem.assemble_scalar(form), op=MPI.SUM)


def n_cells(tm):
    return tm.mesh.topology.index_map(tm.mesh.topology.dim).size_global


def test_collapse_2d_structured_cells_of_size_d():
    L, H, d = 1.2, 0.6, 0.05
    tm = collapse_box_2d(COMM, L, H, d)
    nx, ny = 24, 12
    assert tm.info["n_x"] == nx and tm.info["n_y"] == ny and tm.info["dx"] == pytest.approx(d)
    assert n_cells(tm) == 2 * nx * ny  # transfinite triangles: two per d × d square
    for name, length in (("bottom", L), ("top", L), ("left", H), ("right", H)):
        assert measure(tm, name) == pytest.approx(length, rel=1e-12)
    assert measure(tm) == pytest.approx(L * H, rel=1e-12)
    quads = collapse_box_2d(COMM, L, H, d, cell="quadrilateral")
    assert n_cells(quads) == nx * ny
    assert tm.h_max == pytest.approx(math.hypot(d, d), rel=1e-9)


def test_collapse_3d_structured_spanwise_10d():
    L, H, Lz, d = 0.6, 0.3, 0.5, 0.05
    tm = collapse_box_3d(COMM, L, H, Lz, d)  # Δz = 10 d = 0.5: one spanwise layer
    assert (tm.info["n_x"], tm.info["n_y"], tm.info["n_z"]) == (12, 6, 1)
    assert n_cells(tm) == 6 * 12 * 6 * 1  # transfinite tets: 6 per hexahedral block
    for name, area in (("bottom", L * Lz), ("left", H * Lz), ("back", L * H), ("front", L * H)):
        assert measure(tm, name) == pytest.approx(area, rel=1e-12)
    hexes = collapse_box_3d(COMM, L, H, 0.2, d, dz=0.1, cell="hexahedron")
    assert n_cells(hexes) == 12 * 6 * 2
    assert measure(hexes) == pytest.approx(L * H * 0.2, rel=1e-12)


def test_dfg_channel_geometry():
    g = DFG_GEOMETRY
    tm = dfg_channel(COMM, h_cylinder=0.01, h_far=0.04, order=2)
    assert set(tm.facet_names) == {"inflow", "outflow", "walls", "cylinder"}
    # quadratic geometry: the cylinder perimeter π D and the fluid area H L − π r² to O(θ⁴)
    # (θ ≈ h/r the angle of one facet), against O(θ²) ≈ 1e-3 for straight facets
    err2 = abs(measure(tm, "cylinder") / (2 * math.pi * g["r"]) - 1)
    lin = dfg_channel(COMM, h_cylinder=0.01, h_far=0.04, order=1)
    err1 = abs(measure(lin, "cylinder") / (2 * math.pi * g["r"]) - 1)
    assert err2 < 1e-5 and err2 < 1e-2 * err1, (err1, err2)
    assert measure(tm) == pytest.approx(g["L"] * g["H"] - math.pi * g["r"] ** 2, rel=1e-6)
    assert measure(tm, "walls") == pytest.approx(2 * g["L"], rel=1e-12)
    assert measure(tm, "inflow") == pytest.approx(g["H"], rel=1e-12)


def test_box_mesh_tags_and_errors():
    tm = box_mesh(COMM, [3, 4, 2], lower=[0, 0, 0], upper=[3.0, 1.0, 2.0])
    assert measure(tm, "top") == pytest.approx(6.0, rel=1e-12)
    assert measure(tm, "front") == pytest.approx(3.0, rel=1e-12)
    with pytest.raises(ValueError, match="unknown facet tag name"):
        tm.tag("roof")
    with pytest.raises(ValueError, match="cell"):
        box_mesh(COMM, [2, 2], cell="hexahedron")
    with pytest.raises(ValueError, match="lower < upper"):
        box_mesh(COMM, [2, 2], lower=[0, 0], upper=[1, 0])
    with pytest.raises(ValueError, match="d must be > 0"):
        collapse_box_2d(COMM, 1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="h_cylinder"):
        dfg_channel(COMM, h_cylinder=0.1, h_far=0.01)


def test_xdmf_cache_roundtrip(tmp_path: Path):
    a = collapse_box_2d(COMM, 1.0, 0.5, 0.1, cache_dir=tmp_path)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert any(f.endswith(".xdmf") for f in files) and any(f.endswith(".json") for f in files)
    b = collapse_box_2d(COMM, 1.0, 0.5, 0.1, cache_dir=tmp_path)  # read back from the cache
    assert n_cells(a) == n_cells(b) and b.facet_names == a.facet_names
    for name in ("bottom", "left"):
        assert measure(b, name) == pytest.approx(measure(a, name), rel=1e-14)
    meta = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert meta["info"]["d"] == 0.1


MPI_SCRIPT = """
import json, sys
import dolfinx_solver
from mpi4py import MPI
from meshes.collapse import collapse_box_2d
from meshes.dfg import dfg_channel
import ufl
from dolfinx import fem
out = {}
for name, tm in (("collapse", collapse_box_2d(MPI.COMM_WORLD, 1.0, 0.5, 0.05)),
                 ("dfg", dfg_channel(MPI.COMM_WORLD, 0.01, 0.04))):
    ds = ufl.Measure("ds", domain=tm.mesh, subdomain_data=tm.facet_tags)
    out[name] = {"cells": tm.mesh.topology.index_map(2).size_global,
                 "lengths": {k: MPI.COMM_WORLD.allreduce(fem.assemble_scalar(fem.form(
                     fem.Constant(tm.mesh, 1.0) * ds(v))), op=MPI.SUM) for k, v in tm.facet_names.items()}}
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps(out))
"""


@pytest.mark.mpi
def test_meshes_on_two_ranks_equal_one(run_mpi, tmp_path):
    script = tmp_path / "mesh_mpi.py"
    script.write_text(MPI_SCRIPT)
    one = json.loads(run_mpi(script, n=1, in_process=True).stdout.strip().splitlines()[-1])
    two = json.loads(run_mpi(script, n=2).stdout.strip().splitlines()[-1])
    for name in one:
        assert one[name]["cells"] == two[name]["cells"]
        for k, v in one[name]["lengths"].items():
            assert two[name]["lengths"][k] == pytest.approx(v, rel=1e-12)
    assert np.isclose(one["dfg"]["lengths"]["cylinder"], 2 * math.pi * 0.05, rtol=1e-5)
