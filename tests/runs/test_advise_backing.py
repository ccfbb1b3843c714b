"""The backing of `vansfem advise` (docs/speed_accuracy.md §4): the committed scenes sit in their regimes,
and the advice agrees with what was measured on them.

The measurements themselves are documented study commands (minutes each), not tests; what is tested here
is that the scenes they ran on still advise as the table says, so that the table cannot drift from the
code. The thresholds are those of the module docstring of `vansfem.runs.advise` (Courrech du Pont et al.
2003's O(1) transitions).
"""

from pathlib import Path

import pytest

from vansfem.runs.advise import advise
from vansfem.runs.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("scene, regime", [("speed_accuracy.toml", "viscous"),
                                           ("advise_inertial.toml", "inertial"),
                                           ("advise_free_fall.toml", "free-fall")])
def test_advise_backing_scenes_sit_in_their_regimes(scene, regime):
    advice = advise(load_scene(ROOT / "scenes" / scene))
    assert advice.regime == regime
    assert f"regime: {regime}" in advice.report()


def test_advise_backing_in_deep_free_fall_every_fluid_term_goes_with_the_fluid():
    # measured at St = 50, r = 25: the dry run, and the runs without inertia, without the Re_p
    # correction or at eta_eff order 0, are all within the noise floor of the full model (a second random
    # column), so no term of the fluid can be "keep" while the fluid itself can go
    advice = advise(load_scene(ROOT / "scenes" / "advise_free_fall.toml"))
    terms = {t.key: t for t in advice.terms}
    assert not terms["fluid.model"].matters and terms["fluid.model"].recommended == "none"
    for key in ("fluid.inertia", "fluid.reynolds_correction", "fluid.viscosity_order", "fluid.dimension"):
        assert not terms[key].matters, key
        assert terms[key].reason.startswith("with the fluid (which can go, above)"), terms[key].reason
    # the expected Reynolds numbers alone would keep inertia and the correction (Re_H = 46, Re_col = 2.9)
    assert advice.re_column > 1 and advice.re_column_grain > 1


def test_advise_backing_the_inertial_scene_keeps_the_fluid():
    # measured at St = 3, r = 1.6: the dry run's front is 5.5 d from the full model's (noise floor 0.22 d)
    terms = {t.key: t for t in advise(load_scene(ROOT / "scenes" / "advise_inertial.toml")).terms}
    assert terms["fluid.model"].matters
