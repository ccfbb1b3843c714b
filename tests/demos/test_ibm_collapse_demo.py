"""The reduced IBM/DEM collapse demo runs quick on 1 and 2 ranks and ends in its own asserts.

Checked numbers: before the release the walls (floor, back wall and gate by friction) carry the grains'
buoyant weight Σ(m_j − ρV_j^α)g,
which the DEM only gets through the IBM force (1.4) (the DEM applies m g, F_j carries −ρV^α g), to 5 %
(the relaxed cut column's contact fluctuation); the hydrodynamic force of the column at rest is its
buoyancy ρ g ΣV_j^α (Archimedes) to 5 %; 2 ranks give the grains' positions of 1 rank to 10⁻⁹ d (the
monolithic direct solve: round-off, amplified by the DEM over the run).
"""

import json
from pathlib import Path

import numpy as np
import pytest

from dem.diagnostics import load_timeseries
from vansfem.runs.outputs import read_hydro_forces

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demos" / "ibm_collapse.py"

pytestmark = [pytest.mark.fluid]


def _check(out: Path, n_ranks: int) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_ranks"] == n_ranks
    assert summary["fluid_model"] == "ibm"
    series = load_timeseries(out / "timeseries.csv")
    assert np.all(np.isfinite(series["E_k"])) and summary["runout"] == series["runout"][-1]
    load = summary["rest_load"]
    assert abs(load["wall_load"] / load["buoyant_weight"] - 1) < 0.05, load
    assert abs(load["hydro_force_y"] / load["buoyancy"] - 1) < 0.05, load
    assert (out / "scene.toml").exists() and (out / "si.json").exists()
    assert any((out / "fluid").glob("*.bp")) and (out / "paraview" / "particles.pvd").exists()
    # the force on each grain, F_j of (1.4), at every record: every grain, and at each record its sum is
    # the time series' hydro_force_y (summed in another order: to round-off)
    forces = read_hydro_forces(out)
    assert np.array_equal(forces.ids, np.arange(summary["n_particles"]))
    assert np.allclose(forces.t_star, series["t_star"], rtol=0, atol=1e-12)
    assert np.allclose(forces.F[:, :, 1].sum(axis=1), series["hydro_force_y"], rtol=1e-12, atol=0)
    return summary


@pytest.mark.mpi
# the quick run's record interval is its fluid step, 0.113 √(H_i/g): the driver says so (run in this process)
@pytest.mark.filterwarnings("ignore:the record interval is one step:RuntimeWarning")
def test_ibm_collapse_quick_one_and_two_ranks(tmp_path, run_mpi):
    # the 1-rank run in this process (the demo's own asserts included), the 2-rank one spawned; one fluid
    # step after the warm-up (8 steps with the gate closed, where the rest load is measured): the 10⁻⁹ d
    # bound was set for the amplification of round-off over 2 steps, so it is not looser at 1
    serial = tmp_path / "serial"
    run_mpi(DEMO, "--quick", "--max-steps", "1", "--out", str(serial), n=1, in_process=True)
    s1 = _check(serial, 1)
    mpi = tmp_path / "mpi"
    run_mpi(DEMO, "--quick", "--max-steps", "1", "--out", str(mpi), n=2, timeout=600)
    s2 = _check(mpi, 2)
    x1 = np.load(serial / "final_positions.npy")
    x2 = np.load(mpi / "final_positions.npy")
    d = s1["si"]["d"]
    assert s1["fluid_steps"] == s2["fluid_steps"] > 0
    assert np.abs(x1 - x2).max() < 1e-9 * d, np.abs(x1 - x2).max() / d
    # the forces of rank 0's file: those of 1 rank, to the bar of the positions (relative to the largest)
    f1, f2 = read_hydro_forces(serial).F, read_hydro_forces(mpi).F
    assert np.abs(f1 - f2).max() < 1e-9 * np.abs(f1).max(), np.abs(f1 - f2).max() / np.abs(f1).max()
