"""fluid.reuse_tolerance: the projection's weight-reuse tolerance δ/d is a scene key (issue 12 §2).

Admitted: a number in [0, 1] d (default 0.01, the former module constant) or "off" (None from Python);
anything else is refused before anything runs, naming the key, the value and the range. The value reaches
`Projector(reuse_tolerance=δ d)` of the VANS model, and survives a scene written and read back (a scene
file has no null, so None must be stored as "off", not dropped into the default).
"""

import math
import types

import pytest

from vansfem.runs.scene import REUSE_TOLERANCE, FluidParameters, Scene, SceneError, load_scene
from vansfem.study import _apply, quick_scene

FLUID = {"model": "A", "stokes": 0.5, "density_ratio": 1.6}


def test_reuse_tolerance_default_is_the_former_constant_and_the_range_is_admitted():
    assert FluidParameters(**FLUID).reuse_tolerance == REUSE_TOLERANCE == 0.01
    for v in (0.0, 0.05, 0.2, 1.0):
        assert FluidParameters(**FLUID, reuse_tolerance=v).reuse_tolerance == v
    assert FluidParameters(**FLUID, reuse_tolerance="off").reuse_tolerance == "off"
    assert FluidParameters(**FLUID, reuse_tolerance=None).reuse_tolerance == "off"


@pytest.mark.parametrize("value, problem", [(2.0, "is out of range"), (-0.01, "is out of range"),
                                            ("none", "is not a number"), (True, "is not a number"),
                                            (math.nan, "is not finite")])
def test_reuse_tolerance_out_of_range_is_refused_naming_key_value_and_range(value, problem):
    with pytest.raises(SceneError) as err:
        FluidParameters(**FLUID, reuse_tolerance=value)
    text = str(err.value)
    assert text.startswith(f"fluid.reuse_tolerance = {value!r} {problem}"), text
    assert "allowed a number in [0, 1] d or 'off'" in text, text
    assert "also invalid" not in text, text      # one field, one message (the union's members merged)


def test_reuse_tolerance_off_survives_a_written_and_read_scene(tmp_path):
    scene = _apply(quick_scene(), {"fluid.reuse_tolerance": None})
    path = tmp_path / "scene.toml"
    path.write_text(scene.to_toml())
    assert load_scene(path).fluid.reuse_tolerance == "off"
    scene = _apply(quick_scene(), {"fluid.reuse_tolerance": 0.2})
    path.write_text(scene.to_toml())
    assert load_scene(path).fluid.reuse_tolerance == 0.2
    assert Scene.from_dict(scene.to_dict()).fluid.reuse_tolerance == 0.2


class _Reached(Exception):
    """Raised by the stand-in Projector once it has the keywords the VANS model built it with."""


def test_reuse_tolerance_reaches_the_projector_of_the_vans_model(monkeypatch):
    # the mesh, the solver and the projector are stood in for: what is checked is the plumbing from the
    # scene key to Projector(reuse_tolerance=δ d), not the projection (tests/coupling/test_projection_reuse.py
    # tests that)
    import dolfinx_solver  # noqa: F401  (before any dolfinx/petsc4py import)

    import meshes.collapse
    import vansfem.coupling.projection
    import vansfem.vans.solver
    from vansfem.runs.fluid_models import VANSModel

    seen = {}

    def projector(*args, **kwargs):
        seen.update(kwargs)
        raise _Reached

    monkeypatch.setattr(meshes.collapse, "collapse_box_2d", lambda *a, **k: type("M", (), {"mesh": None})())
    monkeypatch.setattr(vansfem.vans.solver, "VANSSolver", lambda *a, **k: None)
    monkeypatch.setattr(vansfem.coupling.projection, "Projector", projector)
    for value, expected in ((0.2, 0.2), (0.0, 0.0), ("off", None)):
        scene = _apply(quick_scene(0.05), {"fluid.reuse_tolerance": value})
        # what VANSModel reads of a CollapseSetup before it builds the projector (no column prepared)
        setup = types.SimpleNamespace(scene=scene, si=scene.si(), sim=None, n_sub=1, distributed=False)
        with pytest.raises(_Reached):
            VANSModel(setup, None, None)
        got = seen["reuse_tolerance"]
        assert got is None if expected is None else got == pytest.approx(expected * setup.si.d, rel=1e-12)


def test_reuse_tolerance_is_a_study_axis():
    # `vansfem study --vary fluid.reuse_tolerance=off,0,0.05` (docs/speed_accuracy.md): "off" stays text
    from vansfem.speed_accuracy import study_settings
    from vansfem.study import _parse_axis

    key, values = _parse_axis("fluid.reuse_tolerance=off,0,0.05")
    assert (key, values) == ("fluid.reuse_tolerance", ["off", 0, 0.05])
    settings = study_settings({key: values})
    assert settings[0] == {}
    got = [_apply(quick_scene(), s).fluid.reuse_tolerance for s in settings]
    assert got == [REUSE_TOLERANCE, "off", 0.0, 0.05]
