"""The command line: advise, study and check print what the docs say (no dolfinx needed)."""

import dataclasses

import pytest

from vansfem.runs.cli import main, seed_scene
from vansfem.runs.scene import FluidParameters, Scene, SceneError, TimeParameters
from vansfem.vans.closures import closure_laws


def test_advise_prints_the_regime_of_the_seed(tmp_path, capsys):
    # the seed's case, St = 0.5 and r = 1.6, is viscous (docs/closures.md, Courrech du Pont et al. 2003)
    path = tmp_path / "scene.toml"
    path.write_text(seed_scene().to_toml())
    assert main(["advise", str(path)]) == 0
    assert "regime: viscous" in capsys.readouterr().out


def test_study_help_and_check_memory_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as ok:
        main(["study", "--help"])
    assert ok.value.code == 0
    path = tmp_path / "scene.toml"
    path.write_text(seed_scene().to_toml())
    assert main(["check", str(path)]) == 0
    assert "memory estimate" in capsys.readouterr().out


def test_a_scene_selects_its_closure_laws():
    f = dataclasses.replace(seed_scene().fluid, drag_law="beetstra", viscosity_law="krieger-dougherty")
    drag, visc = closure_laws(f)
    assert drag.kind == "beetstra"
    Scene(fluid=f, time=TimeParameters(fluid_step=0.001))  # admitted: validation builds the same laws
    # the stability bound comes from the chosen law: Beetstra's larger drag gives a smaller step
    with pytest.raises(SceneError, match="time.fluid_step"):
        Scene(fluid=f, time=TimeParameters(fluid_step=0.02))
    # the (1 + Re_p/60) factor belongs to (3.1) only
    with pytest.raises(SceneError, match="fluid.reynolds_correction"):
        FluidParameters(**{**dataclasses.asdict(f), "reynolds_correction": True})
