"""A column below the preparation's minimum is cut from a larger one, for every fluid model (issue 9 §2).

`vansfem run` used to send such a dry or VANS scene to the IBM runner without its fluid model, which
raised. The dry case runs here through the command line and through Python; both must give the same run
(the DEM is deterministic on one rank).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dem.diagnostics import load_timeseries
from vansfem.runs.collapse import run_collapse
from vansfem.runs.preparation import parent_scene
from vansfem.runs.scene import GeometryParameters, OutputParameters, Scene, TimeParameters

ROOT = Path(__file__).resolve().parents[2]

# H_i/d = 0.75 × 6 = 4.5 < 6: cut from the smallest preparable column of a = 0.75, L_i/d = 8
SCENE = Scene(name="cut-dry", geometry=GeometryParameters(aspect_ratio=0.75, column_length=6.0, depth=3.0),
              time=TimeParameters(end_time=0.3), output=OutputParameters(frames=1))


def _check(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "status").read_text().strip() == "finished"
    assert summary["fluid_model"] == "none" and summary["cut"] is True
    assert summary["parent_column_length"] == 8.0
    series = load_timeseries(out / "timeseries.csv")
    d, L_i = summary["si"]["d"], summary["si"]["L_i"]
    # at the release the cut column stands against the gate x = L_i: its front is within one grain of
    # it, and beyond it by no more than a contact overlap (1e-3 d under the column's weight by the
    # stiffness rule of the scene; 10x for the dynamic overlap of the relaxation)
    x_f0 = L_i * (1.0 + series["runout"][0])
    assert L_i - d < x_f0 < L_i + 1e-2 * d
    # the gate removed, the column spreads (a = 0.75 is well above the angle of repose)
    assert series["runout"][-1] > series["runout"][0] + 0.01
    return summary


def test_cut_dry_column_runs_from_python(tmp_path):
    assert SCENE.geometry.needs_cut and not parent_scene(SCENE).geometry.needs_cut
    run_collapse(SCENE, tmp_path / "py", progress=False, log=lambda *a, **k: None)
    _check(tmp_path / "py")


def test_cut_dry_column_runs_from_the_command_line(tmp_path):
    scene_file = tmp_path / "cut.toml"
    scene_file.write_text(SCENE.to_toml())
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "vansfem.runs.cli", "run", str(scene_file), "--out",
                           str(tmp_path / "cli"), "--no-progress"], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    cli = _check(tmp_path / "cli")
    py = run_collapse(SCENE, tmp_path / "py", progress=False, log=lambda *a, **k: None)
    assert cli["n_particles"] == py["n_particles"]
    assert cli["runout"] == py["runout"] and cli["final_positions_sum"] == py["final_positions_sum"]


@pytest.mark.parametrize("model", ["A", "ibm"])
def test_cut_fluid_scenes_get_their_own_fluid_model(model):
    from vansfem.runs.fluid_models import fluid_model_name
    from vansfem.runs.scene import FluidParameters

    fluid = (FluidParameters(model="A", stokes=0.5, density_ratio=1.6) if model == "A" else
             FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, resolution=2, interface="Ro",
                             sigma_over_d=0.25, penalty_number=10.0))
    scene = Scene(geometry=GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0), fluid=fluid,
                  time=TimeParameters(fluid_step=0.02))
    assert scene.geometry.needs_cut
    assert fluid_model_name(scene) == ("vans" if model == "A" else "ibm")


@pytest.mark.fluid
def test_cut_vans_column_runs(tmp_path):
    from vansfem.runs.scene import FluidParameters

    # L_i = 6 d, H_i = 3 d: cut from the quick demo's column (a = 0.5, L_i/d = 12, L_z = 3 d)
    geometry = GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0)
    scene = Scene(name="cut-vans", geometry=geometry,
                  fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6),
                  time=TimeParameters(end_time=0.3, fluid_step=0.02), output=OutputParameters(frames=1))
    summary = run_collapse(scene, tmp_path, progress=False, log=lambda *a, **k: None, max_steps=6)
    assert summary["fluid_model"] == "vans" and summary["cut"] is True
    assert summary["parent_column_length"] == 12.0 and summary["fluid_steps"] == 6
    # the exchange ledger balances and the fluid volume is conserved to solver tolerance (as the demo)
    assert summary["exchange_residual"] < 1e-10
    assert summary["max_mass_residual"] < 1e-12
    assert (tmp_path / "status").read_text().strip() == "finished"
