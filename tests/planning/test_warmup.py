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


EVERY_KERNEL = """
import importlib, json, pkgutil
import m4bt.perception, m4bt.planning
from numba.core.registry import CPUDispatcher
from m4bt.config import M4Config
from m4bt.warmup import warm_up_kernels

modules = [importlib.import_module(info.name) for package in (m4bt.perception, m4bt.planning)
           for info in pkgutil.iter_modules(package.__path__, package.__name__ + ".")]
warm_up_kernels(M4Config())
print(json.dumps({f"{module.__name__}.{name}": len(kernel.signatures) for module in modules
                  for name, kernel in vars(module).items()
                  if isinstance(kernel, CPUDispatcher) and kernel.__module__ == module.__name__}))
"""
CALLED_FROM_PYTHON = {
    "m4bt.perception.elevation_map._fuse_scan_kernel",
    "m4bt.planning.astar._floor_cost",
    "m4bt.planning.astar._search_chunk",
    "m4bt.planning.astar._trace",
    "m4bt.planning.dstar_lite._changed_cells",
    "m4bt.planning.dstar_lite.apply_changes",
    "m4bt.planning.dstar_lite.compute_shortest_path",
    "m4bt.planning.dstar_lite.trace_path",
    "m4bt.planning.energy._invalid_count",
    "m4bt.planning.footprint._clearance",
    "m4bt.planning.footprint._hits",
    "m4bt.planning.inflation._inflate",
    "m4bt.planning.pruning.prune_indices",
    "m4bt.planning.raster.polyline_integral",
}
"""The kernels that the planner, the kept search, the controller and map fusion call from Python
(the others are called by these, and compile or load with them)."""


def test_the_warm_up_compiles_every_kernel_that_a_mission_calls() -> None:
    """In a fresh process, after the warm-up, every kernel that planning and fusion call from
    Python is compiled (or loaded from the cache), so that no mission's plan compiles one inside
    its time budget on a fresh install: the third plan, which repairs the kept search, once did."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, "-c", EVERY_KERNEL], env=env, capture_output=True, text=True, timeout=280, check=True
    )
    compiled = json.loads(run.stdout)
    assert set(compiled) >= CALLED_FROM_PYTHON, CALLED_FROM_PYTHON - set(compiled)
    missing = sorted(name for name in CALLED_FROM_PYTHON if not compiled[name])
    assert not missing, missing
