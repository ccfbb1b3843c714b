"""The immersed-collapse demo: the reduced run (--quick) obeys the physics of a collapse, the full run
reproduces the seed's mesoscale case as measured (docs/coupling.md), on 1 and 2 ranks."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dem.diagnostics import load_timeseries

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demos" / "immersed_collapse.py"


def _check(out: Path, n_ranks: int) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    for key in ("runout", "T95", "n_particles", "n_ranks", "wall_time_s", "timings_s", "code_version"):
        assert key in summary
    assert summary["n_ranks"] == n_ranks
    assert (out / "status").read_text().strip() == "finished"
    series = load_timeseries(out / "timeseries.csv")
    si = summary["si"]
    assert summary["runout"] == series["runout"][-1]
    # The front never recedes: X_f is the foremost grain of the connected pile, and while the column
    # spreads (the quick run stops at t√(g/H_i) = 1.5, long before rest) the grains at the front move
    # with the flow; at St = 0.5 (the viscous regime of Courrech du Pont et al. 2003, docs/design.md §2:
    # the drag, not the grain's inertia, sets its motion) no grain is thrown ahead of the pile to fall
    # back. A recession would be a grain moving against the flow or leaving the pile: no tolerance.
    assert np.all(np.diff(series["X_f"]) >= 0.0), np.diff(series["X_f"]).min() / si["d"]
    assert series["runout"][-1] > series["runout"][0]
    # Energy: the fluid and the contacts only dissipate. The grains' kinetic energy gained (translation
    # and rotation) is at most the potential energy released, less the work of lifting the displaced
    # fluid (the fluid volume in the tank is conserved, so it rises by the volume the grains sink:
    # a factor 1 − ρ_f/ρ_p), plus the elastic energy the contacts (gate included) gave back:
    #   E_k + E_rot <= (1 − ρ_f/ρ_p)(E_p⁰ − E_p) + E_el⁰ − E_el,
    # at every record, to round-off (1e-12 E_p⁰).
    e_p0 = series["E_p"][0]
    released = (1.0 - si["rho_f"] / si["rho_p"]) * (e_p0 - series["E_p"])
    gained = series["E_k"] + series["E_rot"]
    elastic = series["E_el"][0] - series["E_el"]
    assert np.all(gained <= released + elastic + 1e-12 * e_p0), ((gained - released - elastic) / e_p0).max()
    # Fluid volume conserved: the discrete continuity equation holds at every step to the direct
    # solver's round-off (1e-16 relative; 1e-12 leaves room for the conditioning of the saddle point),
    # the volume balance of the summary (largest relative volume lost in one step)
    assert summary["max_mass_residual"] < 1e-12, summary["max_mass_residual"]
    # the scene as run is stored with its SI mapping
    assert (out / "scene.toml").exists() and (out / "si.json").exists()
    assert any((out / "fluid").glob("*.bp"))
    return summary


@pytest.fixture(scope="module")
def serial_quick(tmp_path_factory, run_mpi) -> Path:
    """The quick demo on one rank, in this process, run once for the module (its checks and the 2-rank
    comparison)."""
    out = tmp_path_factory.mktemp("quick") / "serial"
    run_mpi(DEMO, "--quick", "--out", str(out), n=1, in_process=True)
    return out


def test_immersed_collapse_quick(serial_quick):
    _check(serial_quick, 1)


@pytest.mark.mpi
def test_immersed_collapse_quick_two_ranks(tmp_path, run_mpi, serial_quick):
    out = tmp_path / "mpi"
    run_mpi(DEMO, "--quick", "--out", str(out), n=2, timeout=900)
    summary = _check(out, 2)
    # 1 and 2 ranks: the same runout to solver tolerance (relative 1e-6 of L_i)
    serial = json.loads((serial_quick / "summary.json").read_text())
    assert abs(summary["runout"] - serial["runout"]) < 1e-6


# The seed's mesoscale case as measured: `python demos/immersed_collapse.py` (1 rank, the kept LU factors of
# VANSModel) gives runout 0.935 and T95·√(g/H_i) = 28.62, at rest after 1,930 fluid steps (docs/coupling.md,
# "The collapse driver and the reliability of runs"). History: 0.925 / 22.8 (README of an older state),
# 0.9435 / 24.27 (this venv's wheels at 3807f67), 0.918 / 26.6 with the energy-stable skew-symmetric
# convection (docs/vans.md).
# Tolerances from measured sensitivities:
# - runout and the front X_f at fixed times: halving Δt_f moves the front by at most 0.33 d, the weight reuse
#   by at most 0.45 d (docs/coupling.md), so |ΔX_f| <= 0.78 d; in runout units (X_f − L_i)/L_i with
#   L_i = 16 d: 0.78/16 = 0.049;
# - T95 is ill-conditioned: the front creeps by ≈ 0.1 d per time unit near 95 % of its final advance, so
#   round-off alone moves it by several time units. Six runs of the same model that differ only in
#   round-off (fresh or kept LU factors, MUMPS's METIS or AMF ordering, 1 or 2 ranks, summation orders of
#   later commits) gave 26.59, 26.53, 29.30, 23.73, 28.62, 28.36: mean 27.19, sample standard deviation
#   2.03, every one within 3.5 of the mean. The bar is 2.5 σ = 5.1 about that mean; the front curve, whose
#   round-off spread is 0.02–0.32 d at t√(g/H_i) = 5, 10, 20 in three of those runs, is the sharp guard.
RUNOUT, RUNOUT_TOL = 0.935, 0.78 / 16.0
T95, T95_TOL = 27.19, 2.5 * 2.03
# (X_f − L_i)/d at t√(g/H_i) = 5, 10, 20 of the run that gave 0.935 / 28.62
FRONT_TIMES, FRONT_D, FRONT_TOL_D = (5.0, 10.0, 20.0), (6.23, 10.55, 13.29), 0.78


@pytest.mark.slow
def test_immersed_collapse_reproduces_the_mesoscale_case(tmp_path):
    out = tmp_path / "full"
    proc = subprocess.run([sys.executable, str(DEMO), "--out", str(out)], capture_output=True, text=True,
                          timeout=3600, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "at rest"
    assert abs(summary["runout"] - RUNOUT) <= RUNOUT_TOL, summary["runout"]
    assert abs(summary["T95"] - T95) <= T95_TOL, summary["T95"]
    series = load_timeseries(out / "timeseries.csv")
    front = (np.interp(FRONT_TIMES, series["t_star"], series["X_f"]) - series["X_f"][0]) / summary["si"]["d"]
    assert np.all(np.abs(front - FRONT_D) <= FRONT_TOL_D), front
