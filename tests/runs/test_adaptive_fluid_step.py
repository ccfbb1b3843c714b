"""The adaptive fluid step of a VANS/DEM run (scene key ``time.cfl``, issue 14 §2): the step history in
summary.json and fluid_steps.csv respects every cap, and the DEM sub-cycle follows Δt_f.

The scene is the cut column of test_cut_column.py (L_i = 6 d, 43 grains, 928 dofs) with the drag exponent
ξ = 3, whose coupling bound 0.25 τ_p(φ = 0.64) = 0.0061 √(H_i/g) lies below the record interval
0.05 √(H_i/g), and a CFL target 1.5e-4 that the grains' flow reaches: in the measured run all five
constraints (CFL, the coupling's bound, the growth, the record times, the first step) limit some step.
"""

import csv
import math

import numpy as np
import pytest

from vansfem.runs.collapse import run_collapse
from vansfem.runs.driver import RECORD_INTERVAL
from vansfem.runs.scene import FluidParameters, GeometryParameters, OutputParameters, Scene, TimeParameters

CFL = 1.5e-4


def _scene(**time_keys) -> Scene:
    return Scene(name="adaptive", geometry=GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0),
                 fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=3.0),
                 time=TimeParameters(end_time=0.3, fluid_step=0.005, **time_keys),
                 output=OutputParameters(frames=1))


def test_time_cfl_is_checked():
    from vansfem.runs.scene import SceneError

    with pytest.raises(SceneError, match=r"time\.cfl = 0\.0 is out of range"):
        _scene(cfl=0.0)
    with pytest.raises(SceneError, match=r"time\.cfl = 11"):
        _scene(cfl=11.0)
    # only VANS scenes step adaptively
    with pytest.raises(SceneError, match=r"time\.cfl = 0\.5 is out of range: allowed omitted for"):
        Scene(time=TimeParameters(cfl=0.5))
    assert _scene().time.cfl is None


@pytest.mark.fluid
def test_adaptive_step_history_respects_the_caps(tmp_path):
    scene = _scene(cfl=CFL)
    si = scene.si()
    bound = scene.coupling_step_bound()
    summary = run_collapse(scene, tmp_path, progress=False, log=lambda *a, **k: None)
    hist = summary["fluid_step_history"]
    with open(tmp_path / "fluid_steps.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    dt = np.array([float(r["dt_f"]) for r in rows])
    cfl = np.array([float(r["cfl"]) for r in rows])
    n_sub = np.array([int(r["n_sub"]) for r in rows])
    assert len(rows) == hist["n_steps"] == summary["fluid_steps"]
    assert sum(hist["limited_by"].values()) == hist["n_steps"]
    # every constraint limits some step in this run (module docstring), each one is respected
    assert all(hist["limited_by"][k] > 0 for k in ("cfl", "coupling", "growth", "output", "initial"))
    assert np.all(cfl <= CFL * (1 + 1e-9))
    assert np.all(dt <= bound * (1 + 1e-12)) and hist["dt_max_allowed"] == pytest.approx(bound, rel=1e-12)
    assert dt[0] == pytest.approx(scene.time.fluid_step * si.time_unit, rel=1e-12)
    ratio = dt[1:] / dt[:-1]
    assert ratio.max() <= 2.0 * (1 + 1e-12)           # variable-step BDF2 zero-stable below 1 + √2
    # the steps follow on from each other and land on every record time k · 0.05 √(H_i/g)
    assert np.allclose(t[1:], t[:-1] + dt[:-1], rtol=0, atol=1e-12 * si.time_unit)
    ends = (t + dt) / (RECORD_INTERVAL * si.time_unit)
    k = np.round(ends)
    landed = np.abs(ends - k) < 1e-9
    assert set(k[landed].astype(int)) == set(range(1, round(scene.time.end_time / RECORD_INTERVAL) + 1))
    # the DEM sub-cycle follows Δt_f: N_sub = ⌈Δt_f/Δt_p⌉ with the DEM step as prepared (Δt_f/N_sub of the
    # fixed step), so the DEM never steps longer than that
    dt_p = si.dt_fluid / summary["n_sub"]
    assert np.array_equal(n_sub, [math.ceil(x / dt_p - 1e-9) for x in dt])
    assert np.all(dt / n_sub <= dt_p * (1 + 1e-12))
    assert summary["n_dem_steps"] >= int(n_sub.sum())
    # the step statistics in summary.json are those of the CSV
    assert hist["dt_min"] == pytest.approx(dt.min()) and hist["dt_max"] == pytest.approx(dt.max())
    assert hist["dt_median"] == pytest.approx(float(np.median(dt)))
    # variable steps keep the exchange ledger and the fluid volume balance exact (as the fixed step)
    assert summary["exchange_residual"] < 1e-10
    assert summary["max_mass_residual"] < 1e-12
    assert (tmp_path / "status").read_text().strip() == "finished"


@pytest.mark.fluid
def test_implicit_exchange_lets_the_adaptive_step_pass_the_coupling_bound(tmp_path):
    # fluid.exchange = "implicit" has no bound 0.25 τ_p (coupling_step_bound() = inf): the CFL target and
    # the record times set Δt_f, which grows past the semi-implicit exchange's bound (measured: 0.025
    # against 0.0061 √(H_i/g)); the run's end time is the controller's Δt_max and never limits a step
    scene = Scene(name="adaptive-implicit", geometry=_scene().geometry,
                  fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=3.0,
                                        exchange="implicit"),
                  time=TimeParameters(end_time=0.2, fluid_step=0.005, cfl=CFL),
                  output=OutputParameters(frames=1))
    assert scene.coupling_step_bound() == math.inf
    semi_bound = _scene().coupling_step_bound()
    summary = run_collapse(scene, tmp_path, progress=False, log=lambda *a, **k: None)
    hist = summary["fluid_step_history"]
    assert hist["dt_max"] > 2 * semi_bound, hist
    assert hist["cfl_max"] <= CFL * (1 + 1e-9) and hist["limited_by"]["end_time"] == 0, hist
    assert hist["limited_by"]["cfl"] > 0 and hist["limited_by"]["output"] > 0, hist
    assert summary["exchange_residual"] < 1e-10 and summary["max_mass_residual"] < 1e-12
