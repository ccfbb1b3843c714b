"""1 rank vs 2 ranks: the same projected fields and particle values to 1e-12 (docs/design.md §5).

Every rank holds all particles and works on its own cells; the per-particle sums are combined by
allreduce, so the results may differ between partitions only by the order of floating-point sums.
mpi_projection.py prints the numbers (fields gathered and sorted by dof coordinates).
"""

import json
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid, pytest.mark.mpi]


def _run(run_mpi, n):
    proc = run_mpi(HERE / "mpi_projection.py", n=n, timeout=300)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


@pytest.fixture(scope="module")
def results(run_mpi):
    return {n: _run(run_mpi, n) for n in (1, 2)}


def test_one_vs_two_ranks_identical(results):
    r1, r2 = results[1], results[2]
    assert r1.keys() == r2.keys()
    compared = 0
    for case, d1 in r1.items():
        for name, a in d1.items():
            b = r2[case][name]
            if isinstance(a, list):
                a, b = np.asarray(a), np.asarray(b)
                assert a.shape == b.shape, f"{case}/{name}"
                scale = max(np.abs(a).max(), 1e-300)
                np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale, err_msg=f"{case}/{name}")
                compared += a.size
            else:
                assert b == pytest.approx(a, rel=1e-12, abs=0), f"{case}/{name}"
    assert compared > 10_000
    # the move between the two interpolations took particles into other cells
    assert r1["interp_1"]["n_relocated"] > 0
    assert r1["interp_1"]["n_relocated"] == r2["interp_1"]["n_relocated"]
