"""The one collapse driver: a dry run stays free of dolfinx, and every fluid model has the interface."""

import subprocess
import sys
from pathlib import Path

import pytest

from vansfem.runs.fluid_models import DryModel, FluidModel, IBMModel, VANSModel, make_fluid_model
from vansfem.runs.preparation import prepare
from vansfem.runs.scene import GeometryParameters, OutputParameters, Scene, TimeParameters

ROOT = Path(__file__).resolve().parents[2]


def test_a_dry_run_never_imports_dolfinx(tmp_path):
    code = (
        "import sys\n"
        "from vansfem.runs.driver import run\n"
        "from vansfem.runs.scene import GeometryParameters, OutputParameters, Scene, TimeParameters\n"
        "s = Scene(geometry=GeometryParameters(aspect_ratio=0.75, column_length=8, depth=3),\n"
        "          time=TimeParameters(end_time=0.1), output=OutputParameters(frames=1))\n"
        f"run(s, {str(tmp_path)!r}, progress=False, log=lambda *a, **k: None)\n"
        "assert 'dolfinx' not in sys.modules and 'petsc4py' not in sys.modules, 'dolfinx imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize("model", [DryModel, VANSModel, IBMModel])
def test_every_fluid_model_has_the_interface(model):
    # the Protocol's methods and attributes, on the classes (building a fluid needs a mesh)
    for name in ("setup", "advance", "record", "write", "snapshot", "summary", "timings", "finish",
                 "state_dict", "load_state_dict"):
        assert callable(getattr(model, name)), name
    for name in ("name", "extra_columns", "is_fluid", "can_checkpoint"):
        assert hasattr(model, name), name


def test_a_fluid_model_other_than_the_scenes_is_refused_by_name():
    scene = Scene(geometry=GeometryParameters(aspect_ratio=0.75, column_length=8, depth=3),
                  time=TimeParameters(end_time=0.1), output=OutputParameters(frames=1))
    setup = prepare(scene, log=lambda *a, **k: None)
    assert isinstance(make_fluid_model(setup, None, None), FluidModel)
    with pytest.raises(ValueError, match="fluid model = 'vans' is out of range for fluid.model = 'none': "
                                         "allowed 'none'"):
        make_fluid_model(setup, None, None, "vans")
