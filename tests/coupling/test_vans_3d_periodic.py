"""The 3D VANS/DEM collapse, periodic in z for the fluid as for the grains (the seed's spanwise geometry).

A column cut from the quick demo's (a = 0.5, L_i = 6 d, L_z = 3 d, Δz_V = d) runs 4 fluid steps through
the collapse driver: the exchange ledger balances to round-off (momentum, vansfem.coupling.step) and
the fluid volume is conserved to the direct solver's round-off, as in 2D; the solver's periodic
reduction itself is checked against an exact flow in tests/vans/test_periodic_vans.py. On 2 ranks the
coupled 3D periodic step (a thrown cloud of 120 grains, 6 fluid steps, in the spawn of
tests/coupling/mpi_coupling_cases.py: ledger, fluid volume and the 1-rank run) is
tests/coupling/test_coupling_mpi.py::test_mpi_3d_periodic_coupling_on_two_ranks_agrees_with_1_rank.
"""

import pytest

pytestmark = pytest.mark.fluid


def test_3d_collapse_with_periodic_fluid_conserves_momentum_and_volume(tmp_path):
    from vansfem.runs.driver import run
    from vansfem.runs.scene import FluidParameters as Fluid
    from vansfem.runs.scene import GeometryParameters, OutputParameters, Scene, TimeParameters

    geometry = GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0)
    scene = Scene(name="cut-vans-3d", geometry=geometry,
                  fluid=Fluid(model="A", stokes=0.5, density_ratio=1.6, dimension="3d", cell_depth=1.0),
                  time=TimeParameters(end_time=0.3, fluid_step=0.02), output=OutputParameters(frames=1))
    summary = run(scene, tmp_path, progress=False, log=lambda *a, **k: None, max_steps=4)
    assert summary["fluid_model"] == "vans" and summary["fluid_steps"] == 4
    assert summary["exchange_residual"] < 1e-10
    assert summary["max_mass_residual"] < 1e-12
