"""VTX output (u, p, ε, p̃) and the convergence-study helper."""

import csv
import math

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from mpi4py import MPI  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.study import convergence_study, observed_rate  # noqa: E402
from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure  # noqa: E402
from vansfem.vans.io import VANSWriter, reduced_pressure  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402


def test_vtx_output_and_reduced_pressure_at_rest(tmp_path):
    # Fluid at rest under gravity with p = 0 on the top: p̃ = (p − ρ g (L_y − y))/(ρ g H_i) = 0.
    tm = box_mesh(MPI.COMM_WORLD, [6, 6], upper=[1.0, 0.5])
    s = VANSSolver(tm, [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), Pressure("top")],
                   rho=1000.0, eta=1e-3, gravity=(0.0, -9.81))
    s.set_particle_fields(eps=lambda x: 0.5 + 0.4 * x[0], beta=1e3)
    with VANSWriter(s, tmp_path / "out", H_i=0.2) as w:
        for _ in range(2):
            s.step(1e-2)
            w.write()
    assert np.max(np.abs(w.p_tilde.x.array)) < 1e-12
    assert np.allclose(w.eps_out.x.array.min(), 0.5) and np.allclose(w.eps_out.x.array.max(), 0.9)
    if MPI.COMM_WORLD.rank == 0:
        for name in ("u.bp", "fields.bp"):
            assert (tmp_path / "out" / name).is_dir()
            assert any((tmp_path / "out" / name).iterdir())
    assert reduced_pressure(1000 * 9.81 * 0.3, 1000.0, 9.81, 0.5, 0.2, 0.2) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="H_i"):
        reduced_pressure(0.0, 1000.0, 9.81, 0.5, 0.0, 0.2)


def test_convergence_study_helper(tmp_path):
    # e = 3 h² + exact: the fitted order is 2 to round-off; the files hold the same numbers.
    table = convergence_study(lambda n: {"h": 1 / n, "dofs": n * n, "L2_x": 3 / n**2, "H1_x": 1 / n},
                              [4, 8, 16], "synthetic", tmp_path, x_key="h")
    assert table.rates["L2_x"] == pytest.approx(2.0, abs=1e-12)
    assert table.rates["H1_x"] == pytest.approx(1.0, abs=1e-12)
    assert table.pairwise["L2_x"] == pytest.approx([2.0, 2.0], abs=1e-12)
    if MPI.COMM_WORLD.rank == 0:
        rows = list(csv.DictReader((tmp_path / "synthetic.csv").open()))
        assert [float(r["L2_x"]) for r in rows] == pytest.approx([3 / 16, 3 / 64, 3 / 256])
        assert "Fitted orders" in (tmp_path / "synthetic.md").read_text()
        assert (tmp_path / "synthetic.png").stat().st_size > 1000
    assert observed_rate([1, 0.5], [1, 0.25]) == pytest.approx(2.0)
    assert math.isclose(observed_rate([0.1, 0.01], [1e-2, 1e-5]), 3.0)
    with pytest.raises(ValueError):
        observed_rate([1.0], [1.0])
