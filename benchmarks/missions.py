"""Missions: whole simulated runs on generated worlds and the shipped missions, ours against a baseline.

Each world is run twice on the full stack (the default tree, perception at full fidelity,
planning, control, the simulated robot): with the mission's own configuration ("ours", the
energy-aware planner) and with an occupancy-only baseline (``energy.terrain_weight`` 0 and
``planner.lethal_cost`` 100, the thesis's, so every cell below 100 costs the same per metre,
and ``modes.impassable_cost`` 99, so no such cost sends it into the air). Generated worlds
(:func:`generated_mission`) are 10 m x 5 m rooms with a cloth across the straight route, plus
seeded clutter.

Figures (one JSON object with ``--json``), over the generated worlds unless named otherwise:

- ``success_rate``: share of our runs that SUCCEEDED; ``baseline_success_rate`` likewise.
- ``lethal_contacts``: contacts with impassable ground summed over our runs (all worlds).
- ``realtime_factor``: median of sim time / wall time over our runs (all worlds), at the
  fidelity in ``fidelity`` (every 20,000-point scan fused at 10 Hz, ...); ``realtime_factor_min``
  the slowest run's.
- The oracle (:mod:`benchmarks.oracle`, on each world's true heights and materials):
  ``ground_worlds``, the generated worlds where a ground route exists and is cheaper than flying
  on every leg; ``ground_success_rate``, the share of those we reached with no flight;
  ``unneeded_flights``, our flights there; ``energy_vs_oracle``, our total energy over the
  oracle's (the cheaper of its ground route and flying, per leg) on the generated worlds.
- ``controller_aborts`` (the controller gave up, before any recovery), ``stuck_fired`` and
  ``recoveries`` (ground recoveries started): counts over all our runs.
- ``realtime_factor_logging``: the same median over our runs, each run a second time right
  after the first with ``tree.btlog`` and ``run.mcap`` written (as ``m4bt run`` does);
  ``logging_realtime_ratio`` is the median of the per-run ratios (the issue asks >= 0.9).
  ``--no-logging`` skips the second runs.
- ``terrain_cost_reduction_pct`` / ``distance_increase_pct``: ours against the baseline,
  summed over the worlds where both succeeded (terrain cost of the driven ground path on the
  world's reference costmap; distance driven plus flown). The ``ground_`` figures are the same
  over the worlds where both succeeded with no flight, the thesis's comparison of two ground
  paths (``ground_compared_worlds``): where the baseline flies, its distance is a straight hop.
  The reference costmap is the one the perception would build from the true heights, its T
  corrected to the network's training prior where the pipeline corrects it
  (``perception.prior_correction``); ``terrain_cost_network_t``, ``baseline_terrain_cost_network_t``
  and ``terrain_cost_reduction_network_t_pct`` are the same over the same worlds on the reference
  from the network's own T (equal to the others when the correction is off).
- ``oracle_compared_worlds``, ``oracle_distance_m``, ``oracle_distance_increase_pct``,
  ``distance_vs_oracle_pct``: over the worlds both drove where the oracle has a ground route, its
  shortest route against the baseline's distance, and ours against it.
- ``energy_j``: total by mode over our runs (all worlds), and ``baseline_energy_j``.
- ``runs``: one entry per run (world, planner, outcome, reason, time, distance, energy by mode,
  terrain cost, lethal contacts, mode switches, wall time, real-time factor).
- ``wall_s``: the whole suite's wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from benchmarks.oracle import oracle_legs
from m4bt.config import apply_overrides
from m4bt.executive.events import Event, EventLog
from m4bt.executive.mission import Mission, load_mission
from m4bt.executive.runner import run_mission
from m4bt.report import EVENTS_FILE, build_summary, write_run_folder

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_MISSIONS = (
    "highbay_cloth",
    "narrow_passage",
    "blocked_goal",
    "stuck_on_rubble",
    "long_detour",
    "patrol",
)
GENERATED_WORLDS = 30
WORLD_SIZE_M = (10.0, 5.0)
START_XY = (1.0, 2.5)
GOAL_X_M = 9.0
GOAL_Y_RANGE_M = (1.5, 3.5)
ROUTE_CLOTH_X_RANGE_M = (3.5, 6.5)
"""The cloth across the route is centred at an x drawn from this range, on the start-goal line."""
ROUTE_CLOTH_DEPTH_M = (0.8, 1.5)
"""Extent of that cloth along the route."""
ROUTE_CLOTH_SPAN_M = (1.5, 2.6)
"""Extent of that cloth across the route (the room is 5 m wide, so a way around is left)."""
START_RUNWAY_M = 1.2
"""Clutter also keeps clear of the point this far ahead of the start: the robot drives the costmap's
warm-up (3 s) before it sees anything, and must not meet a box on the way."""
TIME_LIMIT_S = 150.0
SIM_CONFIG = {
    "executive": {"tick_rate_hz": 20.0},
    "costmap": {"initial_cost": -1, "warmup_updates": 6},
    "elevation_map": {"time_variance_m2_per_s": 0.0, "robot_ground_radius_m": 0.4},
    "planner": {
        "unknown_cost": 5,
        "lethal_cost": 81,
        "inflation_radius_m": 0.4,
    },
    "detectors": {"spin_duration_s": 3.0},
    "perception": {"traversability_period_s": 0.45, "torch_threads": 1},
}
"""The configuration of the generated missions: the shipped missions' (see docs/missions.md)."""
BASELINE_CONFIG = {
    "energy": {"terrain_weight": 0.0},
    "planner": {"lethal_cost": 100},
    "modes": {"impassable_cost": 99},
}
"""The occupancy-only baseline's overrides, applied on top of a mission's configuration: every
cell below the thesis's lethal 100 costs the same per metre, and no such cost sends it into the air."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--worlds", type=int, default=GENERATED_WORLDS, help=f"generated worlds (default {GENERATED_WORLDS})"
    )
    parser.add_argument("--seed", type=int, default=0, help="first world seed (world i uses seed + i)")
    parser.add_argument("--no-shipped", action="store_true", help="skip the shipped missions")
    parser.add_argument("--no-baseline", action="store_true", help="run our planner only")
    parser.add_argument(
        "--no-logging",
        action="store_true",
        help="skip the second run of each of ours with tree.btlog and run.mcap (realtime_factor_logging)",
    )
    parser.add_argument(
        "--reports",
        type=Path,
        default=None,
        help="write each run's folder (summary, events, report.png) here",
    )


def generated_mission(seed: int) -> dict[str, Any]:
    """The mission file content of generated world ``seed``: walls around a 10 m x 5 m room, a
    cloth across the straight route from the start to the goal, and seeded clutter."""
    rng = np.random.default_rng(seed)
    size_x, size_y = WORLD_SIZE_M
    goal = (GOAL_X_M, round(float(rng.uniform(*GOAL_Y_RANGE_M)), 2))
    cloth_x = float(rng.uniform(*ROUTE_CLOTH_X_RANGE_M))
    fraction = (cloth_x - START_XY[0]) / (goal[0] - START_XY[0])
    cloth_y = START_XY[1] + fraction * (goal[1] - START_XY[1])
    inset = 0.05
    walls = [
        (inset, inset, size_x - inset, inset),
        (inset, size_y - inset, size_x - inset, size_y - inset),
        (inset, inset, inset, size_y - inset),
        (size_x - inset, inset, size_x - inset, size_y - inset),
    ]
    features: list[dict[str, Any]] = [
        {"type": "wall", "x0": x0, "y0": y0, "x1": x1, "y1": y1} for x0, y0, x1, y1 in walls
    ]
    features.append(
        {
            "type": "cloth",
            "x": round(cloth_x, 2),
            "y": round(cloth_y, 2),
            "length_m": round(float(rng.uniform(*ROUTE_CLOTH_DEPTH_M)), 2),
            "width_m": round(float(rng.uniform(*ROUTE_CLOTH_SPAN_M)), 2),
            "yaw_rad": round(float(rng.uniform(-0.4, 0.4)), 3),
            "seed": int(rng.integers(0, 2**31 - 1)),
        }
    )
    world = {
        "size_m": list(WORLD_SIZE_M),
        "start": {"x": START_XY[0], "y": START_XY[1], "yaw_rad": 0.0},
        "features": features,
        "generate": {
            "seed": seed,
            "boxes": 4,
            "cloths": 1,
            "rubble": 1,
            "ramps": 0,
            "planks": 1,
            "steps": 0,
            "keep_clear": [
                list(START_XY),
                [START_XY[0] + START_RUNWAY_M, START_XY[1]],
                list(goal),
                [round(cloth_x, 2), round(cloth_y, 2)],
            ],
            "keep_clear_radius_m": 1.0,
        },
    }
    return {
        "doc": f"Generated world {seed} of the missions bench.",
        "tree": str(ROOT / "trees" / "default.yaml"),
        "world": world,
        "goals": [list(goal)],
        "config": SIM_CONFIG,
        "time_limit_s": TIME_LIMIT_S,
        "backend": "sim",
    }


def baseline(mission: Mission) -> Mission:
    """``mission`` with the occupancy-only planner (:data:`BASELINE_CONFIG`)."""
    return dataclasses.replace(mission, config=apply_overrides(mission.config, BASELINE_CONFIG))


def run_one(
    mission: Mission, world: str, planner: str, reports: Path | None = None, logs_folder: Path | None = None
) -> dict[str, Any]:
    """Run ``mission`` to its end on the simulator; its figures as one ``runs`` entry.

    With ``reports``, the run's folder is written to ``reports/<world>-<planner>``. With
    ``logs_folder``, the run writes ``tree.btlog`` and ``run.mcap`` there, as ``m4bt run`` does.
    """
    from m4bt.observe.observer import RunLogs
    from m4bt.sim.backend import create_backend  # torch and numba: only when a run starts

    backend = create_backend(mission)
    start = backend.world.start
    legs = oracle_legs(backend.world, mission.config, (start.x, start.y), mission.goals)
    folder = reports / f"{world}-{planner}" if reports is not None else None
    events = EventLog.to_file(backend.clock, folder / EVENTS_FILE) if folder else EventLog(backend.clock)
    logs = (
        RunLogs(logs_folder, backend.services, backend.clock, mission.config.observe, time.time_ns())
        if logs_folder is not None
        else None
    )
    result = run_mission(
        mission,
        backend,
        events=events,
        observers=logs.observers if logs is not None else (),
        tap_services=logs.tap if logs is not None else None,
    )
    events.close()
    record = backend.run_record()
    if logs is not None:
        logs.close(record)
    backend.close()
    counts = event_counts(events.events)
    if folder is not None:
        summary = write_run_folder(folder, mission.file, result, events.events, record, mission.config.report)
    else:
        summary = build_summary(mission.file, result, events.events, record)
    return {
        "world": world,
        "planner": planner,
        "outcome": summary["outcome"],
        "reason": summary["reason"],
        "reason_trail": summary["reason_trail"],
        "time_s": summary["time_s"],
        "distance_m": summary["distance_m"]["total"],
        "distance_by_mode_m": {k: v for k, v in summary["distance_m"].items() if k != "total"},
        "energy_j": summary["energy_j"],
        "terrain_cost": summary["terrain_cost"],
        "terrain_cost_network_t": summary["terrain_cost_network_t"],
        "lethal_contacts": summary["lethal_contacts"],
        "mode_switches": summary["mode_switches"],
        "flights": sum(1 for switch in summary["mode_switch_list"] if switch["to"] == "aerial"),
        **counts,
        "oracle": {
            "ground_route": all(leg.ground_route for leg in legs),
            "ground_cheaper": all(leg.ground_cheaper for leg in legs),
            "energy_j": round(sum(leg.best_j for leg in legs), 1),
            "ground_j": [round(leg.ground_j, 1) if leg.ground_route else None for leg in legs],
            "ground_m": (
                round(sum(leg.ground_m for leg in legs), 3) if all(leg.ground_route for leg in legs) else None
            ),
            "aerial_j": [round(leg.aerial_j, 1) for leg in legs],
        },
        "wall_s": summary["wall_s"],
        "realtime_factor": summary["realtime_factor"],
        "fidelity": summary["fidelity"],
        "perception_rate_hz": summary["perception"]["rate_hz"],
        "traversability_rate_hz": summary["perception"]["traversability_rate_hz"],
        "planning_rate_hz": summary["planning"]["rate_hz"],
        "control_rate_hz": summary["control"]["rate_hz"],
    }


def event_counts(events: Sequence[Event]) -> dict[str, int]:
    """Controller aborts (FollowPath failures, before any recovery), STUCK firings and ground
    recoveries started, counted in a run's events."""
    return {
        "controller_aborts": sum(
            1 for e in events if e.kind == "status" and e.node.endswith("/FollowPath") and e.new == "FAILURE"
        ),
        "stuck_fired": sum(
            1 for e in events if e.kind == "detector_fired" and e.detail.get("reason") == "STUCK"
        ),
        "recoveries": sum(1 for e in events if e.kind == "recovery_started"),
    }


def oracle_figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Our runs against the oracle (docs/missions.md): over the worlds where a ground route exists
    and is cheaper than flying, the share reached without a flight and the flights there; the
    counts over every run; our total energy over the oracle's."""
    ground_worlds = [run for run in runs if run["oracle"]["ground_cheaper"]]
    oracle_j = sum(run["oracle"]["energy_j"] for run in runs)
    ours_j = sum(run["energy_j"]["total"] for run in runs)
    return {
        "ground_worlds": len(ground_worlds),
        "ground_success_rate": round(
            sum(1 for run in ground_worlds if run["outcome"] == "SUCCEEDED" and run["flights"] == 0)
            / len(ground_worlds),
            3,
        )
        if ground_worlds
        else None,
        "unneeded_flights": sum(run["flights"] for run in ground_worlds),
        "energy_vs_oracle": round(ours_j / oracle_j, 3) if oracle_j else None,
        "oracle_energy_j": round(oracle_j, 1),
    }


def energy_totals(runs: list[dict[str, Any]]) -> dict[str, float]:
    """Energy (J) summed over ``runs``, by mode and in total."""
    keys = ("ground", "transform", "aerial", "total")
    return {key: round(sum(run["energy_j"][key] for run in runs), 1) for key in keys}


def comparison(ours: list[dict[str, Any]], base: list[dict[str, Any]]) -> dict[str, Any]:
    """Terrain cost and distance of ours against the baseline over the worlds both completed."""
    by_world = {run["world"]: run for run in base}
    pairs = [
        (run, by_world[run["world"]])
        for run in ours
        if run["world"] in by_world
        and run["outcome"] == "SUCCEEDED"
        and by_world[run["world"]]["outcome"] == "SUCCEEDED"
    ]
    driven = [(a, b) for a, b in pairs if a["flights"] == 0 and b["flights"] == 0]
    return {
        "compared_worlds": len(pairs),
        **_pair_figures(pairs, ""),
        **_terrain_cost_figures(pairs, "", "_network_t"),
        "ground_compared_worlds": len(driven),
        **_pair_figures(driven, "ground_"),
        **_oracle_distance_figures(driven),
    }


def _terrain_cost_figures(
    pairs: list[tuple[dict[str, Any], dict[str, Any]]], prefix: str, suffix: str
) -> dict[str, Any]:
    """The runs' ``terrain_cost{suffix}`` summed over ``pairs`` (ours, baseline) and our reduction
    in %; ``suffix`` "_network_t": on the reference from the network's own T, without the pipeline's
    prior correction (the same figures when it is off)."""
    ours_cost = sum(a[f"terrain_cost{suffix}"] for a, _ in pairs)
    base_cost = sum(b[f"terrain_cost{suffix}"] for _, b in pairs)
    return {
        f"{prefix}terrain_cost{suffix}": round(ours_cost, 3),
        f"{prefix}baseline_terrain_cost{suffix}": round(base_cost, 3),
        f"{prefix}terrain_cost_reduction{suffix}_pct": round(100.0 * (1.0 - ours_cost / base_cost), 2)
        if base_cost
        else 0.0,
    }


def _oracle_distance_figures(driven: list[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
    """Over the worlds both drove where the oracle has a ground route: the oracle's shortest route
    against the baseline's driven distance (what any planner that keeps off impassable ground must
    add at least), and our distance against the oracle's (what exploring an unseen world adds)."""
    known = [(a, b) for a, b in driven if a.get("oracle", {}).get("ground_m") is not None]
    oracle_m = sum(a["oracle"]["ground_m"] for a, _ in known)
    ours_m = sum(a["distance_m"] for a, _ in known)
    base_m = sum(b["distance_m"] for _, b in known)
    return {
        "oracle_compared_worlds": len(known),
        "oracle_distance_m": round(oracle_m, 3),
        "oracle_distance_increase_pct": round(100.0 * (oracle_m / base_m - 1.0), 2) if base_m else 0.0,
        "distance_vs_oracle_pct": round(100.0 * (ours_m / oracle_m - 1.0), 2) if oracle_m else 0.0,
    }


def _pair_figures(pairs: list[tuple[dict[str, Any], dict[str, Any]]], prefix: str) -> dict[str, Any]:
    """Terrain cost and distance (m) summed over ``pairs`` (ours, baseline), and their ratios in %."""
    ours_distance = sum(a["distance_m"] for a, _ in pairs)
    base_distance = sum(b["distance_m"] for _, b in pairs)
    increase = round(100.0 * (ours_distance / base_distance - 1.0), 2) if base_distance else 0.0
    return {
        **_terrain_cost_figures(pairs, prefix, ""),
        f"{prefix}distance_m": round(ours_distance, 3),
        f"{prefix}baseline_distance_m": round(base_distance, 3),
        f"{prefix}distance_increase_pct": increase,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    started_s = time.perf_counter()
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="m4bt-bench-missions-") as folder:
        for index in range(args.worlds):
            seed = args.seed + index
            path = Path(folder) / f"world_{seed:03d}.yaml"
            path.write_text(yaml.safe_dump(generated_mission(seed), sort_keys=False), encoding="utf-8")
            mission = load_mission(path)
            runs.append(run_one(mission, f"generated_{seed:03d}", "ours", args.reports))
            if not args.no_logging:
                runs[-1]["realtime_factor_logging"] = logged_realtime_factor(mission, f"generated_{seed:03d}")
            if not args.no_baseline:
                runs.append(run_one(baseline(mission), f"generated_{seed:03d}", "baseline", args.reports))
    if not args.no_shipped:
        for name in SHIPPED_MISSIONS:
            mission = load_mission(ROOT / "missions" / f"{name}.yaml")
            runs.append(run_one(mission, name, "ours", args.reports))
            if not args.no_logging:
                runs[-1]["realtime_factor_logging"] = logged_realtime_factor(mission, name)
            if not args.no_baseline:
                runs.append(run_one(baseline(mission), name, "baseline", args.reports))
    generated = [run for run in runs if run["world"].startswith("generated_")]
    ours = [run for run in generated if run["planner"] == "ours"]
    base = [run for run in generated if run["planner"] == "baseline"]
    ours_all = [run for run in runs if run["planner"] == "ours"]
    base_all = [run for run in runs if run["planner"] == "baseline"]
    figures: dict[str, Any] = {
        "generated_worlds": len(ours),
        "success_rate": round(_share(ours), 3),
        "baseline_success_rate": round(_share(base), 3) if base else None,
        "shipped_missions_succeeded": sum(
            1
            for run in ours_all
            if not run["world"].startswith("generated_") and run["outcome"] == "SUCCEEDED"
        ),
        "lethal_contacts": sum(run["lethal_contacts"] for run in ours_all),
        "baseline_lethal_contacts": sum(run["lethal_contacts"] for run in base_all),
        "realtime_factor": (
            round(statistics.median(run["realtime_factor"] for run in ours_all), 3) if ours_all else 0.0
        ),
        "realtime_factor_min": round(min((run["realtime_factor"] for run in ours_all), default=0.0), 3),
    }
    figures |= oracle_figures(ours)
    figures |= {
        key: sum(run[key] for run in ours_all) for key in ("controller_aborts", "stuck_fired", "recoveries")
    }
    logged = [run for run in ours_all if "realtime_factor_logging" in run]
    if logged:
        figures["realtime_factor_logging"] = round(
            statistics.median(run["realtime_factor_logging"] for run in logged), 3
        )
        figures["logging_realtime_ratio"] = round(
            statistics.median(run["realtime_factor_logging"] / run["realtime_factor"] for run in logged), 3
        )
    figures |= comparison(ours, base)
    figures |= {
        "energy_j": energy_totals(ours_all),
        "baseline_energy_j": energy_totals(base_all),
        "fidelity": ours_all[0]["fidelity"] if ours_all else {},
        "measured_rates_hz": {
            key: round(statistics.median(run[key] for run in ours_all), 2) if ours_all else 0.0
            for key in ("perception_rate_hz", "traversability_rate_hz", "planning_rate_hz", "control_rate_hz")
        },
        "sim_time_s": round(sum(run["time_s"] for run in runs), 1),
        "wall_s": round(time.perf_counter() - started_s, 1),
        "runs": runs,
    }
    return figures


def logged_realtime_factor(mission: Mission, world: str) -> float:
    """The realtime factor of ``mission`` run again, right after, with ``tree.btlog`` and ``run.mcap``."""
    with tempfile.TemporaryDirectory(prefix="m4bt-bench-logs-") as folder:
        return float(run_one(mission, world, "ours", logs_folder=Path(folder))["realtime_factor"])


def _share(runs: list[dict[str, Any]]) -> float:
    """Share of ``runs`` that SUCCEEDED (0 for none)."""
    return sum(1 for run in runs if run["outcome"] == "SUCCEEDED") / len(runs) if runs else 0.0
