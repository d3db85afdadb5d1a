"""Cold start: with an empty numba cache, the first plan after the warm-up does not time out."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FIRST_PLAN = """
import json
import numpy as np
from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.planning.astar import GroundPlanner
from m4bt.types import CostGrid
from m4bt.warmup import warm_up_kernels

config = M4Config()
warmup_s = warm_up_kernels(config)
data = np.full((200, 200), 20, dtype=np.int8)
data[20:180, 100] = 100
grid = CostGrid(data, 0.1, 0.0, 0.0)
result = GroundPlanner(config.planner, config.energy, clock=WallClock()).plan(grid, (1.0, 10.0), (19.0, 10.0))
print(json.dumps({"warmup_s": warmup_s, "reason": result.reason.value, "plan_s": result.planning_time_s,
                  "budget_s": config.planner.timeout_s}))
"""


@pytest.mark.slow
def test_the_first_plan_with_an_empty_numba_cache_does_not_time_out(tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, "-c", FIRST_PLAN], env=env, capture_output=True, text=True, timeout=280, check=True
    )
    figures = json.loads(run.stdout)
    assert figures["reason"] == "NONE", figures
    assert figures["plan_s"] < figures["budget_s"]
    assert any(cache.rglob("*.nbi")), "the cache stayed empty: the kernels did not compile in this run"
