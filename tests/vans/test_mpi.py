"""MMS and DFG on 2 ranks equal 1 rank to 1e-8 (same gmsh/box mesh, different partitions)."""

import json
from pathlib import Path

import pytest

pytestmark = [pytest.mark.fluid, pytest.mark.mpi]

SCRIPT = Path(__file__).with_name("mpi_cases.py")


def test_two_ranks_equal_one(run_mpi):
    from mpi_cases import cases

    one = cases()  # 1 rank in this process (one mpiexec start fewer)
    two = json.loads(run_mpi(SCRIPT, n=2).stdout.strip().splitlines()[-1])
    for case in ("mms2A", "mms3B"):
        assert one[case]["dofs"] == two[case]["dofs"]
        for key in ("L2_u", "H1_u", "L2_p"):
            assert two[case][key] == pytest.approx(one[case][key], rel=1e-8), (case, key)
    for key in ("c_D", "c_L", "dp"):
        assert two["dfg"][key] == pytest.approx(one["dfg"][key], rel=1e-8), key
    assert one["dfg"]["c_D"] == pytest.approx(5.57954, rel=5e-3)
