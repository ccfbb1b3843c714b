"""The scene's SI values: a frozen record with the names of docs/design.md §2, stored as si.json."""

import dataclasses
import json
import math

import pytest

from vansfem.runs.scene import FluidParameters, Scene
from vansfem.runs.si import SIValues


def test_si_values_are_frozen_and_named_as_the_symbols():
    si = Scene(fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6)).si()
    assert isinstance(si, SIValues)
    with pytest.raises(dataclasses.FrozenInstanceError):
        si.d = 1.0
    # r = √(ρ_p/ρ_f) and the time unit √(H_i/g) (docs/design.md §2), from the record's own values
    assert si.r == pytest.approx(math.sqrt(si.rho_p / si.rho_f), rel=1e-14)
    assert si.time_unit == pytest.approx(math.sqrt(si.H_i / si.g), rel=1e-14)
    assert si.dx is None and si.penalty_number is None


def test_dry_scene_has_no_fluid_groups_and_as_dict_round_trips_through_json():
    si = Scene().si()
    assert si.St is None and si.r is None and si.rho_f == 0.0
    data = json.loads(json.dumps(si.as_dict()))
    assert "St" not in data and "dx" not in data
    assert SIValues.from_dict(data) == si
    with pytest.raises(ValueError, match="unknown SI value"):
        SIValues.from_dict({**data, "nope": 1.0})


def test_ibm_cell_count_is_the_box_in_whole_cells():
    s = Scene(fluid=FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, resolution=3,
                                    interface="Ro", sigma_over_d=1 / 3, penalty_number=10.0))
    si = s.si()
    # L_x = 3 L_i = 48 d, L_y = 0.8 L_i = 12.8 d, L_z = 5 d at Δx = d/3: 144, 38.4 → 38, 15 cells
    assert si.ibm_cells == (144, 38, 15)
    assert si.penalty_time == si.dt_fluid
    with pytest.raises(ValueError, match="dx = None"):
        _ = Scene().si().ibm_cells
