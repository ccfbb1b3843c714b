"""What the VANS/DEM coupling needs of the distributed DEM, in-process on one rank (MPI.COMM_SELF).

`DistributedSimulation.carry`: per-grain arrays of the caller follow their grains through the cell sort of
every rebuild (and, on more ranks, the migrations: tests/coupling/test_coupling_mpi.py). A velocity edit
(`set_owned_velocity`, the implicit exchange's correction) is taken as the serial `Simulation` takes an edit
of ``state.v``: the forces are re-evaluated with the new velocities before the next step. Reference: the
serial Simulation; tolerance: round-off of the other summation order (tests/dem/test_dem_mpi.py: δ_order ≈
6·10⁻¹⁰ d on this periodic bed after 4000 steps; here 400 steps, bound 10⁻⁹ d and 10⁻⁷ of the stream speed).
"""

from pathlib import Path

import numpy as np
from mpi4py import MPI

from dem.parallel import DistributedSimulation
from dem.simulation import Simulation

HERE = Path(__file__).resolve().parent


def _bed():
    import importlib.util

    spec = importlib.util.spec_from_file_location("mpi_dem_cases", HERE / "mpi_dem_cases.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_mpi_carried_arrays_follow_their_grains_and_a_velocity_edit_matches_serial():
    cases = _bed()
    st, cm, dom = cases.column(periodic_x=True)
    dist = DistributedSimulation(st, cm, dom, comm=MPI.COMM_SELF, gravity=cases.GRAVITY)
    serial = Simulation(st.copy(), cm, dom, gravity=cases.GRAVITY)
    gid = dist.global_ids
    dist.carry({"id": gid.astype(float), "vec": np.column_stack([gid, 2 * gid, 3 * gid]).astype(float)})
    rebuilds = dist.n_rebuilds
    dist.step(200)
    serial.step(200)
    assert dist.n_rebuilds > rebuilds                    # the grains were re-sorted at least once
    gid = dist.global_ids
    c = dist.carried()
    np.testing.assert_array_equal(c["id"], gid)
    np.testing.assert_array_equal(c["vec"], np.column_stack([gid, 2 * gid, 3 * gid]))
    # the same velocity kick on both (by global id), then 200 more steps
    kick = np.zeros((st.n, 3))
    kick[:, 1] = 0.05 * cases.STREAM * np.sin(np.arange(st.n))
    serial.state.v[:] = serial.state.v + kick
    dist.set_owned_velocity(dist.owned("v") + kick[dist.global_ids])
    dist.step(200)
    serial.step(200)
    g = dist.gather()
    dx = np.abs(cases.periodic_dx(g["x"], serial.state.x, dom.length[0])).max() / cases.D
    dv = np.abs(g["v"] - serial.state.v).max() / cases.STREAM
    # measured 0 and 2·10⁻¹⁷; without the re-evaluation of the forces after the edit (the dashpots keep
    # the old velocities for one step) 4.7·10⁻⁴ d and 5.9·10⁻³ STREAM
    assert dx < 1e-9 and dv < 1e-7, (dx, dv)
