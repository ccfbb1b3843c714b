"""Shared pytest fixtures.

`mpiexec` is the one from the venv's `mpich` wheel (beside the interpreter), so that `mpiexec -n 2`
uses the same MPI as mpi4py/petsc4py.
"""

import contextlib
import io
import os
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# One BLAS/OpenMP thread per process, set before numpy, PETSc or MUMPS load their BLAS (the xdist
# workers and every subprocess inherit it): the suite's workers and 2-rank runs already use the cores,
# and a threaded BLAS reduces in a run-dependent order, which would make bit-for-bit comparisons (the
# checkpoint tests) depend on the thread timing.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# MPICH ranks busy-poll while they wait. MPIR_CVAR_ENABLE_HEAVY_YIELD=1 (a nanosleep instead of a sched_yield
# in the progress loop) is deliberately NOT set: it helps long waits and hurts short ones, which most 2-rank
# cases are. Measured (MPICH 5.0.2, ch4, user + sys, 2-core machine shared with other jobs, load 3-4):
# rank 1 waiting 8 s in a barrier (`mpiexec -n 2 python -c "import time; from mpi4py import MPI;
# c = MPI.COMM_WORLD; c.rank or time.sleep(8); c.barrier()"`) 8.4 CPU-s by default, 3.0 with it; but the
# 2-rank direct-forcing cases of tests/ibm/test_ibm_direct.py (`mpiexec -n 2 python tests/ibm/direct_cases.py`
# with its CASES2) 23-34 CPU-s in 19-42 s by default, 43-45 CPU-s in 83 s with it (26 CPU-s in 46 s with
# MPIR_CVAR_POLLS_BEFORE_YIELD=100000 too).

ROOT = Path(__file__).resolve().parents[1]


def _mpiexec() -> str | None:
    here = Path(sys.executable).parent / "mpiexec"
    if here.exists():
        return str(here)
    return shutil.which("mpiexec")


@pytest.fixture(scope="session")
def mpiexec() -> str:
    exe = _mpiexec()
    if exe is None:
        pytest.fail("mpiexec not found beside the interpreter nor on PATH (the mpich wheel provides it)")
    return exe


def run_script_in_process(script: str | Path, *args: str) -> subprocess.CompletedProcess:
    """Run `python <script> args` as ``__main__`` in this process (1 rank: MPI.COMM_WORLD is this process).

    What the script prints (Python's stdout) is returned as the ``stdout`` of a CompletedProcess, as a spawn
    would give it. It saves a spawn's start-up (python, dolfinx, vansfem, numba's cache: ≈ 2 CPU-s); the
    scripts run this way keep no state between runs but their PETSc options, whose prefixes are their own.
    """
    script = Path(script)
    argv, path = sys.argv[:], sys.path[:]
    sys.argv = [str(script), *map(str, args)]
    sys.path.insert(0, str(script.parent))          # as `python script` does: its siblings import
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            try:
                runpy.run_path(str(script), run_name="__main__")
            except SystemExit as exc:
                if exc.code not in (None, 0):
                    pytest.fail(f"{script} {' '.join(map(str, args))} (in process) exited with {exc.code}:\n"
                                f"{out.getvalue()}")
    finally:
        sys.argv, sys.path[:] = argv, path
    return subprocess.CompletedProcess([str(script), *map(str, args)], 0, out.getvalue(), "")


@pytest.fixture(scope="session")
def run_mpi(mpiexec):
    """Run `python <script> args` on n ranks; return the CompletedProcess, failing on a non-zero code.

    ``in_process=True`` (n = 1 only) runs the script in this process instead (`run_script_in_process`).
    """

    def _run(script: str | Path, *args: str, n: int = 2, timeout: float = 600.0, in_process: bool = False):
        if in_process:
            assert n == 1, "in_process runs on this one rank"
            return run_script_in_process(script, *args)
        env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
        cmd = [mpiexec, "-n", str(n), sys.executable, str(script), *map(str, args)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
        if proc.returncode != 0:
            pytest.fail(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
        return proc

    return _run


def warm_dem_kernels() -> None:
    """Compile the DEM's numba kernels (cache=True) once, by a few steps of 12 grains in a collapse's box.

    On a fresh clone no kernel is cached yet: every process that steps a DEM first compiles them (≈ 25 CPU-s),
    and the suite starts several at once (the xdist workers, both ranks of the first `mpiexec -n 2`). Done
    here, before the workers start, the others load them from the cache. The signatures are the collapse's
    (linear contact, walls, a gate, periodic z); the pile mask of the front is compiled too.
    """
    import numpy as np

    from dem.contact import ContactModel
    from dem.diagnostics import pile_mask
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import Domain, PlaneWall

    d = 1e-3
    x = np.array([[(i % 4 + 0.6) * 1.05 * d, (i // 4 + 0.6) * 1.05 * d, 1.5 * d] for i in range(12)])
    state = ParticleState.from_arrays(x, np.full(12, d / 2), np.full(12, 2500.0))
    gate = PlaneWall(name="gate", point=np.array([5 * d, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]))
    box = Domain.box([0.0, 0.0, 0.0], [10 * d, 6 * d, 3 * d], periodic=(False, False, True),
                     extra_walls=(gate,))
    contact = ContactModel(law="linear", stiffness_normal=1e3, restitution=0.9, friction=0.5)
    sim = Simulation(state, contact, box)
    sim.step(5)
    pile_mask(sim.state.x, sim.state.radius, d, L_z=3 * d)


def pytest_sessionstart(session: pytest.Session) -> None:
    """On a fresh clone (no cached DEM kernel yet), compile the DEM kernels here, once (`warm_dem_kernels`).

    Only in the controlling process (not in an xdist worker, which starts after this), and only when the
    cache index of the DEM's step kernel is missing: with a warm cache this costs a glob.
    """
    if hasattr(session.config, "workerinput") or os.environ.get("NUMBA_DISABLE_JIT", "0") != "0":
        return
    folder = os.environ.get("NUMBA_CACHE_DIR")        # numba's cache: beside the source, or under this
    find = Path(folder).rglob if folder else (ROOT / "dem" / "__pycache__").glob
    if next(iter(find("integrate.run_steps-*.nbi")), None) is None:
        warm_dem_kernels()


# module- or session-scoped fixtures that are cheap or per test: sharing one does not tie tests together
_UNSHARED = {"tmp_path_factory", "run_mpi", "mpiexec", "worker_id", "testrun_uid"}


def _shared_fixtures(item: pytest.Item) -> set[str]:
    defs = item._fixtureinfo.name2fixturedefs
    return {n for n, d in defs.items()
            if d[-1].scope in ("module", "package", "session") and n not in _UNSHARED}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``-n N --dist loadgroup``): two 2-rank runs never share the cores.

    Every test that launches ``mpiexec -n 2`` (marked ``mpi``) goes to one "mpi" worker, with the tests of
    its module that share a module-scoped fixture with it (so that the fixture is computed once); the
    other tests are grouped by module (their module-scoped fixtures), and run beside the MPI ones.
    """
    if not config.pluginmanager.hasplugin("xdist"):
        return
    mpi_fixtures: dict[str, set[str]] = {}
    for it in items:
        if it.get_closest_marker("mpi"):
            mod = it.nodeid.split("::", 1)[0]
            mpi_fixtures.setdefault(mod, set()).update(_shared_fixtures(it))
    for it in items:
        mod = it.nodeid.split("::", 1)[0]
        tied = it.get_closest_marker("mpi") or (_shared_fixtures(it) & mpi_fixtures.get(mod, set()))
        it.add_marker(pytest.mark.xdist_group("mpi" if tied else mod))
