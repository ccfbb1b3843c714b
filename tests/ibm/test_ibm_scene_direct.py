"""The direct forcing in IBM scenes: ``fluid.forcing``, its fluid step (the convective CFL step), the runner.

The step of the direct forcing is Δt_f = C Δx/√(g H_i) (`vansfem.runs.si.ibm_values`, docs/ibm.md §10), a
closed form checked here; no penalty number sets it, so a scene that gives one with the direct forcing, or
asks for the direct forcing with the monolithic scheme (which has no predicted velocity), is refused by name.
"""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vansfem.runs.scene import FluidParameters, GeometryParameters, Scene, SceneError, ibm_cost, load_scene
from vansfem.runs.si import IBM_CFL

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demos" / "ibm_collapse.py"


def _scene(**kw):
    base = dict(model="ibm", stokes=0.5, density_ratio=1.6, resolution=20.0, interface="Ri",
                sigma_over_d=0.065, forcing="direct")
    base.update(kw)
    return Scene(geometry=GeometryParameters(depth=5.0), fluid=FluidParameters(**base))


def test_direct_forcing_step_is_the_convective_cfl_step():
    s = _scene()
    si = s.si()
    # Δt_f = C Δx/√(g H_i): with H_i = a L_i = 8 d and Δx = d/20, H_i/(C Δx) = 320 steps per √(H_i/g)
    assert si.dt_fluid == pytest.approx(IBM_CFL * si.dx / math.sqrt(si.g * si.H_i), rel=1e-14)
    assert si.time_unit / si.dt_fluid == pytest.approx(8 * 20 / IBM_CFL, rel=1e-12)
    # the recorded Λ is the step's viscous number ρΔx²/(ηΔt_f); time.fluid_step is not used
    assert si.penalty_number == pytest.approx(si.rho_f * si.dx**2 / (si.eta * si.dt_fluid), rel=1e-14)
    other = dataclasses.replace(s, time=dataclasses.replace(s.time, fluid_step=0.5))
    assert other.si().dt_fluid == si.dt_fluid
    # the cost estimate prices the step the runner takes, and the penalty's for the same scene
    c = ibm_cost(s, step_rate=1e-5, end_time=1.0)
    assert c["dt_fluid"] == si.dt_fluid and c["forcing"] == "direct"
    pen = ibm_cost(s, forcing="penalty", step_rate=1e-5, end_time=1.0)
    assert pen["dt_fluid"] == pytest.approx(s.time.fluid_step * si.time_unit, rel=1e-14)


def test_direct_forcing_cost_matches_the_full_scene_estimate():
    # scenes/ibm_full.toml (penalty, Λ = 100) and the same scene with the direct forcing: one owner of the
    # CFL step, so both routes give the same direct estimate
    full = load_scene(ROOT / "scenes" / "ibm_full.toml")
    direct = dataclasses.replace(full, fluid=dataclasses.replace(full.fluid, penalty_number=None,
                                                                 forcing="direct"))
    a, b = ibm_cost(full), ibm_cost(direct)
    assert a["dt_fluid"] == pytest.approx(b["dt_fluid"], rel=1e-14)
    assert a["core_hours"] == pytest.approx(b["core_hours"], rel=1e-12)


@pytest.mark.parametrize(
    "kw, fragment",
    [
        ({"scheme": "monolithic"},
         "fluid.forcing = 'direct' is out of range for fluid.scheme = 'monolithic'"),
        ({"penalty_number": 10.0},
         "fluid.penalty_number = 10.0 is out of range for fluid.forcing = 'direct'"),
        ({"forcing": "brinkman"}, "fluid.forcing = 'brinkman'"),
        ({"forcing_iterations": 0}, "fluid.forcing_iterations = 0"),
    ],
)
def test_bad_direct_forcing_is_refused_by_name(kw, fragment):
    with pytest.raises(SceneError) as err:
        _scene(**kw)
    assert fragment in str(err.value)


@pytest.mark.slow
@pytest.mark.mpi
def test_direct_forcing_quick_collapse_one_and_two_ranks(tmp_path, run_mpi):
    # the runner on the direct forcing (IBMModel → IBMFlow(forcing="direct")): the rest checks of the
    # penalty demo (walls carry the buoyant weight, the fluid the buoyancy, to 5 %: the relaxed column's
    # contact fluctuation; measured 0.991 and 1.008 after a 4-step warm-up) and 2 ranks = 1 rank: the fluid
    # agrees to its Krylov tolerance (1e-10; the first step's F, T to 1e-7 in tests/ibm/test_ibm_direct.py),
    # which the stiff-contact DEM sub-steps may amplify (the first version, whose resting column rang: 5.7e-5
    # d in the positions and 7e-5 in the column's hydrodynamic force; with the solenoidal rate term and the
    # buoyancy start, docs/ibm.md §3: 8e-14 d and 2e-13); an inconsistent partition (a ghost grain missed)
    # moves both by O(1)
    runs = {}
    for n in (1, 2):
        out = tmp_path / f"r{n}"
        args = ("--quick", "--forcing", "direct", "--max-steps", "2", "--out", str(out))
        if n == 1:
            proc = subprocess.run([sys.executable, str(DEMO), *args], capture_output=True, text=True,
                                  timeout=600, cwd=ROOT)
            assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        else:
            run_mpi(DEMO, *args, n=2, timeout=600)
        s = json.loads((out / "summary.json").read_text())
        assert s["n_ranks"] == n and s["forcing"] == "direct"
        load = s["rest_load"]
        assert abs(load["wall_load"] / load["buoyant_weight"] - 1) < 0.05, load
        assert abs(load["hydro_force_y"] / load["buoyancy"] - 1) < 0.05, load
        assert s["dt_fluid"] == pytest.approx(s["si"]["dt_fluid"], rel=1e-14)
        runs[n] = (s, np.load(out / "final_positions.npy"))
    (s1, x1), (s2, x2) = runs[1], runs[2]
    assert s1["fluid_steps"] == s2["fluid_steps"] > 0
    assert np.abs(x1 - x2).max() < 1e-3 * s1["si"]["d"]
    f1, f2 = s1["rest_load"]["hydro_force_y"], s2["rest_load"]["hydro_force_y"]
    assert abs(f1 / f2 - 1) < 1e-3
