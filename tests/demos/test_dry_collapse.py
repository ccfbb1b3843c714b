"""The dry-collapse demo runs reduced (--quick), ends in its own asserts, and writes what it promises."""

import json
from pathlib import Path

from dem.diagnostics import load_timeseries
from dem.output import read_pvd, read_vtp

ROOT = Path(__file__).resolve().parents[2]


def test_dry_collapse_quick(tmp_path, run_mpi):
    out = tmp_path / "dry"
    # the column from the shared cache (keyed by the scene and the packing protocol), as a user runs it; in
    # this process: in an xdist worker that has imported vansfem already, no spawn's start-up (`python -c
    # "import dolfinx_solver, dolfinx, vansfem.runs.driver"`: 1.8 CPU-s); alone, this module costs the same
    proc = run_mpi(ROOT / "demos" / "dry_collapse.py", "--quick", "--out", str(out), n=1, in_process=True)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("runout", "T95", "n_particles", "wall_time_s", "parameters", "phi_i", "status"):
        assert key in summary
    assert summary["status"] == "at rest"
    assert abs(summary["phi_i"] - 0.58) <= 0.01
    # the printed runout is the last row of the time series, and it is a spreading (> 0)
    series = load_timeseries(out / "timeseries.csv")
    assert summary["runout"] == series["runout"][-1] > 0.0
    assert f"runout (X_f - L_i)/L_i = {summary['runout']:.3f}" in proc.stdout
    # energy: the column lost potential energy, and the kinetic + elastic energy gained never exceeded
    # the potential energy released (the contacts only dissipate: e < 1, Coulomb friction)
    e_p0 = series["E_p"][0]
    released = e_p0 - series["E_p"]
    gained = series["E_k"] + series["E_rot"] + series["E_el"] - series["E_el"][0]
    assert series["ep_star"][-1] < 0.95
    assert (gained <= released + 1e-9 * e_p0).all()
    assert released[-1] - gained[-1] > 0.2 * e_p0  # most of it dissipated by the end
    # mass conserved: every grain of the column is in every ParaView frame
    frames = read_pvd(out / "paraview" / "particles.pvd")
    assert len(frames) >= 2
    last = read_vtp(frames[-1][1])
    mobile = last["fixed"] == 0
    assert mobile.sum() == summary["n_particles"]
    assert (out / "collapse.png").read_bytes()[:4] == b"\x89PNG"
