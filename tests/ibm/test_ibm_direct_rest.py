"""Grains at rest in stiff contact with the direct forcing carry their buoyancy (Archimedes).

A stack of six grains resting on the floor (tests/ibm/resting_case.py, the fluid, grains, contacts and step of
the reduced microscale collapse, docs/ibm.md §3 "Grains at rest") starts at the contact overlaps of its
buoyant weight: at rest the fluid must carry Σ_j ρ V_j^α g, so F_y/B = 1 is the exact answer. With the rate
term of (1.4)–(1.5) taken on the velocity-step field ũ (the first version) the stack is unstable (F_y/B
swings through −0.34 … +1.58 within 15 steps, −3 … +6 within 20: ≈ 1.4× per step, a period of 3 steps);
with the solenoidal velocity u = ũ − Δt/(ρc₀)∇φ it stays at 1 to 1.8 % (measured).
"""

import json
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid]


def test_direct_resting_stack_carries_its_buoyancy(run_mpi):
    proc = run_mpi(HERE / "resting_case.py", "stack", json.dumps({"n": 6, "steps": 15}), n=1, in_process=True)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    ratio = np.array(json.loads(line[len("RESULT "):])["force_over_buoyancy"])
    # every step within 5 % of the buoyancy (the tolerance of the runner's rest-load check; measured 1.8 %),
    # and the last ten on average to 1 % (measured ≤ 0.1 %): no ringing, no drift
    assert np.max(np.abs(ratio - 1.0)) < 0.05, ratio
    assert abs(np.mean(ratio[-10:]) - 1.0) < 0.01, ratio
