"""The scene: SI mapping of (St, r) (docs/design.md §2) and rejection of bad scenes."""

import math

import pytest

from vansfem.runs.scene import (
    FluidParameters,
    GeometryParameters,
    ParticleParameters,
    Scene,
    SceneError,
    TimeParameters,
    load_scene,
    stokes_number,
)


def test_stokes_number_of_glass_beads_in_water():
    # Seed §1.3: St = 0.5, r = 1.6 "corresponding typically to glass beads of 150 µm in water".
    # By hand: sqrt(2500*1500*9.81*(150e-6)^3) / (18*sqrt(2)*1e-3) = 0.011143/0.025456 = 0.43773.
    st = stokes_number(2500.0, 1000.0, 1e-3, 150e-6, 9.81)
    assert st == pytest.approx(0.43773, rel=1e-4)
    assert math.sqrt(2500.0 / 1000.0) == pytest.approx(1.58, abs=0.01)


def test_dimensionless_scene_maps_back_to_its_numbers():
    s = Scene(fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6))
    si = s.si()
    # ρ_f = ρ_p / r² and η from St: the SI values must reproduce St and r.
    assert si.rho_f == pytest.approx(2500.0 / 1.6**2, rel=1e-14)
    st = stokes_number(si.rho_p, si.rho_f, si.eta, si.d, si.g)
    assert st == pytest.approx(0.5, rel=1e-12)
    assert si.H_i == pytest.approx(0.5 * 16 * 150e-6, rel=1e-14)
    assert si.time_unit == pytest.approx(math.sqrt(si.H_i / 9.81), rel=1e-14)


def test_toml_round_trip(tmp_path):
    s = Scene(name="x", fluid=FluidParameters(model="B", density=1000.0, viscosity=1e-3),
              time=TimeParameters(fluid_step=0.005))
    path = tmp_path / "scene.toml"
    path.write_text(s.to_toml())
    assert load_scene(path) == s


@pytest.mark.parametrize(
    "data, fragment",
    [
        ({"fluid": {"modle": "A"}}, "unknown key(s) ['modle'] in [fluid]"),
        ({"fluids": {}}, "unknown scene section [fluids]"),
        ({"particles": {"solid_fraction": 0.7}}, "particles.solid_fraction = 0.7"),
        ({"particles": {"solid_fraction": 0.55}}, "particles.solid_fraction = 0.55 is out of range for "
                                                  "contact.friction = 0.5"),
        ({"particles": {"diameter": -1.0}}, "particles.diameter = -1.0"),
        ({"contact": {"restitution": 1.5}}, "contact.restitution = 1.5"),
        ({"contact": {"friction": -0.1}}, "contact.friction = -0.1"),
        ({"fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6, "cell_size": 15.0}},
         "fluid.cell_size = 15.0"),
        ({"fluid": {"model": "A", "stokes": 0.5, "density": 1000.0}}, "not both"),
        ({"time": {"fluid_step": 0.0}}, "time.fluid_step = 0.0"),
        ({"geometry": {"aspect_ratio": 1.0, "tank_height": 0.8}}, "geometry.tank_height = 0.8"),
    ],
)
def test_bad_scenes_are_rejected_by_name(data, fragment):
    with pytest.raises(SceneError) as err:
        Scene.from_dict(data)
    assert fragment in str(err.value)


def test_dry_scene_needs_no_dolfinx():
    import subprocess
    import sys

    code = ("import sys; from vansfem.runs.scene import Scene; Scene().si(); "
            "assert 'dolfinx' not in sys.modules and 'petsc4py' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_defaults_are_the_seed_geometry():
    g, p = GeometryParameters(), ParticleParameters()
    # Seed Table 1 and §1.3: a = 0.5, L_i/d = 16, phi_i = 0.58, L_x ≈ 3 L_i, L_y ≈ 0.8 L_i.
    assert (g.aspect_ratio, g.column_length, p.solid_fraction) == (0.5, 16.0, 0.58)
    assert (g.tank_length, g.tank_height) == (3.0, 0.8)
