"""The fluid solver on 2 ranks, one spawn (tests/vans/mpi_cases.py).

MMS and DFG 2D-1 equal 1 rank to 1e-8 (same gmsh/box mesh, different partitions). The energy inequality,
the quick DFG 2D-2 run and the BDF2 temporal order (issue 14's Done-when: "on 1 and 2 ranks") meet the
physics bounds of their 1-rank tests, at reduced sizes (mpi_cases.py).
"""

import json
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.fluid, pytest.mark.mpi]

SCRIPT = Path(__file__).with_name("mpi_cases.py")
U_M = 1.5


@pytest.fixture(scope="module")
def two_ranks(run_mpi):
    """The JSON of mpi_cases.py on 2 ranks (one spawn for the tests of this module)."""
    return json.loads(run_mpi(SCRIPT, n=2).stdout.strip().splitlines()[-1])


def test_two_ranks_equal_one(two_ranks):
    from mpi_cases import cases

    one = cases()  # 1 rank in this process (one mpiexec start fewer)
    two = two_ranks
    for case in ("mms2A", "mms3B"):
        assert one[case]["dofs"] == two[case]["dofs"]
        for key in ("L2_u", "H1_u", "L2_p"):
            assert two[case][key] == pytest.approx(one[case][key], rel=1e-8), (case, key)
    for key in ("c_D", "c_L", "dp"):
        assert two["dfg"][key] == pytest.approx(one["dfg"][key], rel=1e-8), key
    assert one["dfg"]["c_D"] == pytest.approx(5.57954, rel=5e-3)


def test_energy_inequality_on_two_ranks(two_ranks):
    # the bounds of test_energy.py's DG0 case (closed box, no forcing, ε varying in time, CFL ≥ 10): the
    # kinetic energy non-increasing, its balance E^{n+1} − Eⁿ + N + Δt D = 0 to round-off
    from test_energy import check_dg0_work_free

    check_dg0_work_free(two_ranks["two_rank"]["energy_dg0"], "extrapolated")


def test_energy_stable_dfg_cylinder_quick_on_two_ranks(two_ranks):
    # test_dfg.py's quick bound: from rest at Δt = 0.02 (CFL ≈ 12 at the cylinder) the skew form stays
    # below 2 U_m over all 15 steps (measured 1 rank: 2.44 = 1.6 U_m; the conservative form on the same
    # mesh exceeds 10 U_m by step 9, 1 rank)
    r = two_ranks["two_rank"]["dfg_quick"]
    assert r["steps"] == 15 and max(r["u_max"]) < 2 * U_M, r


def test_bdf2_temporal_order_on_two_ranks(two_ranks):
    # test_mms.py's bound: temporal order of L2(u) and L2(p) ≥ 1.8 (BDF2: 2), mass to round-off
    r = two_ranks["two_rank"]["bdf2"]
    for key in ("L2_u", "L2_p"):
        rate = np.polyfit(np.log(r["dt"]), np.log(r[key]), 1)[0]
        assert rate >= 1.8, (key, rate, r)
    assert max(abs(m) for m in r["mass_residual"]) < 1e-12, r
