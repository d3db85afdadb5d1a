"""Perception figures: elevation-map fusion, costmap update, the whole pipeline, and the CNN's.

Inputs are synthetic scans (:func:`benchmarks.perception_reference.synthetic_scan`) of a
floor with boxes, seen from a robot driving at 0.3 m/s with a scan every 0.1 s, so that the
map recentres as on the robot. The CNN figures come from ``benchmarks/perception_cnn.py``.

``pipeline_loaded_ms`` repeats ``pipeline_ms`` while a busy process of the bench's own spins on
the last CPU. The pipeline runs as configured (incremental traversability on);
``pipeline_full_refresh_ms`` is the same drive with ``incremental_traversability`` off,
``pipeline_whole_map_ms`` with ``traversability_area: map`` (the network on every cell, not only
on the costmap's crop), and ``pipeline_evaluated_fraction`` the median share of the map the
network evaluated per refresh.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import statistics
import time
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from benchmarks.common import busy_process, median_ms, peak_rss_mb
from benchmarks.perception_reference import SequentialKalmanReference, synthetic_scan
from m4bt.config import M4Config
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.perception.costmap import Costmap
from m4bt.perception.device import resolve_device
from m4bt.perception.elevation_map import ElevationMap
from m4bt.perception.pipeline import PerceptionPipeline, perception_threads
from m4bt.perception.traversability import TraversabilityEstimator
from m4bt.types import Pose2D

SENSOR_ORIGIN = (0.0, 0.0, 0.35)
SCAN_PERIOD_S = 0.1
ROBOT_SPEED_MPS = 0.3
YAW_RATE_RAD_S = 0.2


def boxes(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """A floor with a 0.3 m box every 2 m along x (0.6 m x 0.8 m) and a 5 cm plank across y = 1."""
    box = (np.mod(x, 2.0) < 0.6) & (np.abs(y) < 0.4)
    plank = np.abs(y - 1.0) < 0.15
    return np.where(box, 0.3, np.where(plank, 0.05, 0.0))


def drive(scan_index: int) -> tuple[Pose2D, float]:
    """Pose and stamp of scan ``scan_index`` of the benchmark drive."""
    stamp_s = scan_index * SCAN_PERIOD_S
    yaw = YAW_RATE_RAD_S * stamp_s
    distance = ROBOT_SPEED_MPS * stamp_s
    return Pose2D(distance * math.cos(0.1), distance * math.sin(0.1), yaw), stamp_s


def _cnn_module() -> ModuleType | None:
    """``benchmarks.perception_cnn`` (the traversability figures) when it is there."""
    try:
        return importlib.import_module("benchmarks.perception_cnn")
    except ModuleNotFoundError as error:
        if error.name != "benchmarks.perception_cnn":
            raise
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--points", type=int, default=20_000, help="points per scan (one MID-360 scan)")
    parser.add_argument("--fusion-scans", type=int, default=300, help="timed fusion scans")
    parser.add_argument("--reference-scans", type=int, default=8, help="scans checked against the loop")
    parser.add_argument("--costmap-updates", type=int, default=200, help="timed costmap updates")
    parser.add_argument("--pipeline-scans", type=int, default=40, help="timed pipeline scans")
    parser.add_argument("--device", default=None, help="torch device (default: perception.device)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="intra-op threads (default: perception.torch_threads's choice for this machine)",
    )
    cnn = _cnn_module()
    if cnn is not None and hasattr(cnn, "add_arguments"):
        cnn.add_arguments(parser)


def run(args: argparse.Namespace) -> dict[str, Any]:
    config = M4Config()
    if args.torch_threads is not None:
        config = dataclasses.replace(
            config, perception=dataclasses.replace(config.perception, torch_threads=args.torch_threads)
        )
    torch.set_num_threads(perception_threads(config.perception.torch_threads))
    device = resolve_device(args.device if args.device is not None else config.perception.device)
    rng = np.random.default_rng(args.seed)
    figures: dict[str, Any] = {"device": str(device), "torch_threads": torch.get_num_threads()}
    figures.update(_fusion_figures(config, device, rng, args))
    figures.update(_reference_figures(config, rng, args))
    figures.update(_costmap_figures(config, device, rng, args))
    figures.update(_pipeline_figures(config, device, rng, args))
    with busy_process():
        loaded = _pipeline_figures(config, device, np.random.default_rng(args.seed), args)
    figures["pipeline_loaded_ms"] = loaded["pipeline_ms"]
    figures["pipeline_loaded_p95_ms"] = loaded["pipeline_p95_ms"]
    full_refresh = dataclasses.replace(
        config, perception=dataclasses.replace(config.perception, incremental_traversability=False)
    )
    full = _pipeline_figures(full_refresh, device, np.random.default_rng(args.seed), args)
    figures["pipeline_full_refresh_ms"] = full["pipeline_ms"]
    whole_map = dataclasses.replace(
        config, perception=dataclasses.replace(config.perception, traversability_area="map")
    )
    figures["pipeline_whole_map_ms"] = _pipeline_figures(
        whole_map, device, np.random.default_rng(args.seed), args
    )["pipeline_ms"]
    cnn = _cnn_module()
    if cnn is not None:
        figures.update(cnn.cnn_figures(args))
    figures["peak_rss_mb"] = round(peak_rss_mb(), 1)
    return figures


def _synchronise(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _fusion_figures(
    config: M4Config, device: torch.device, rng: np.random.Generator, args: argparse.Namespace
) -> dict[str, Any]:
    """Median time of one whole ``ElevationMap.update`` (transform, filters, gate, fusion, recentring)."""
    elevation_map = ElevationMap(config.elevation_map, device)
    warmup = 20  # compiles the kernel (or loads it from numba's cache) and fills the map
    samples = []
    for scan_index in range(warmup + args.fusion_scans):
        pose, stamp_s = drive(scan_index)
        cloud = synthetic_scan(rng, pose, boxes, points=args.points)
        start = time.perf_counter()
        elevation_map.update(cloud, SENSOR_ORIGIN, pose, stamp_s)
        _synchronise(device)
        samples.append((time.perf_counter() - start) * 1e3)
    fusion_ms = statistics.median(samples[warmup:])
    totals = elevation_map.totals
    pose, stamp_s = drive(warmup + args.fusion_scans)
    big_cloud = synthetic_scan(rng, pose, boxes, points=2_000_000)
    start = time.perf_counter()
    big_stats = elevation_map.update(big_cloud, SENSOR_ORIGIN, pose, stamp_s)
    _synchronise(device)
    big_ms = (time.perf_counter() - start) * 1e3
    return {
        "fusion_backend": elevation_map.fusion_backend,
        "fusion_points_per_scan": args.points,
        "fusion_ms": round(fusion_ms, 3),
        "fusion_p95_ms": round(float(np.percentile(samples[warmup:], 95)), 3),
        "fusion_points_per_s": round(args.points / (fusion_ms / 1e3)),
        "fusion_points_in_map_fraction": round((totals.fused + totals.outliers) / totals.received, 3),
        "fusion_2m_point_cloud_ms": round(big_ms, 2),
        "fusion_2m_point_cloud_subsampled": big_stats.subsampled,
    }


def _reference_figures(
    config: M4Config, rng: np.random.Generator, args: argparse.Namespace
) -> dict[str, Any]:
    """Largest difference between the map and the plain-loop sequential Kalman reference (float64)."""
    elevation_map = ElevationMap(config.elevation_map, "cpu")
    reference = SequentialKalmanReference(config.elevation_map)
    for scan_index in range(args.reference_scans):
        pose, stamp_s = drive(scan_index)
        cloud = synthetic_scan(rng, pose, boxes, points=args.points)
        elevation_map.update(cloud, SENSOR_ORIGIN, pose, stamp_s)
        reference.update(cloud, SENSOR_ORIGIN, pose, stamp_s)
    ref_elevation, ref_variance = reference.layers()
    known = elevation_map.valid.numpy()
    same_cells = bool(np.array_equal(known, ~np.isnan(ref_elevation)))
    error = max(
        float(np.abs(elevation_map.elevation.numpy()[known] - ref_elevation[known]).max()),
        float(np.abs(elevation_map.variance.numpy()[known] - ref_variance[known]).max()),
    )
    return {
        "fusion_vs_sequential_max_abs_err": error if same_cells else math.inf,
        "fusion_vs_sequential_scans": args.reference_scans,
        "fusion_vs_sequential_outliers": elevation_map.totals.outliers,
    }


def _costmap_figures(
    config: M4Config, device: torch.device, rng: np.random.Generator, args: argparse.Namespace
) -> dict[str, Any]:
    """Median time of one ``Costmap.update_from_elevation`` from a traversability layer on ``device``."""
    costmap = Costmap(config.costmap)
    cells = round(config.elevation_map.length_m / config.elevation_map.resolution_m)
    resolution_m = config.elevation_map.resolution_m
    traversability = torch.from_numpy(rng.uniform(0.0, 1.0, (cells, cells)).astype(np.float32)).to(device)
    traversability[:10] = math.nan
    update_index = 0

    def one_update() -> None:
        nonlocal update_index
        corner = (update_index % 50) * resolution_m - 2.5
        centre = corner + cells * resolution_m / 2.0
        costmap.update_from_elevation(traversability, corner, corner, resolution_m, (centre, centre))
        update_index += 1

    for _ in range(config.costmap.warmup_updates):
        one_update()
    return {"costmap_update_ms": round(median_ms(one_update, repeats=args.costmap_updates), 3)}


def _pipeline_figures(
    config: M4Config, device: torch.device, rng: np.random.Generator, args: argparse.Namespace
) -> dict[str, Any]:
    """Median time from one scan in to the costmap out, with the shipped CNN, after the warm-up."""
    pipeline = PerceptionPipeline(config, device=device)
    warmup = config.costmap.warmup_updates + 2
    totals: list[float] = []
    evaluated: list[float] = []
    stages: dict[str, list[float]] = {"fusion_ms": [], "traversability_ms": [], "costmap_ms": []}
    for scan_index in range(warmup + args.pipeline_scans):
        pose, stamp_s = drive(scan_index)
        cloud = synthetic_scan(rng, pose, boxes, points=args.points)
        start = time.perf_counter()
        pipeline.update(PointCloudFrame(cloud, SENSOR_ORIGIN, pose, stamp_s))
        pipeline.costmap()
        if scan_index < warmup:
            continue
        totals.append((time.perf_counter() - start) * 1e3)
        for stage, samples in stages.items():
            samples.append(pipeline.last_timings[stage])
        model = pipeline.model
        if isinstance(model, TraversabilityEstimator):
            evaluated.append(model.last_evaluated_cells / pipeline.elevation_map.cells**2)
    figures: dict[str, Any] = {"pipeline_ms": round(statistics.median(totals), 2)}
    if evaluated:
        figures["pipeline_evaluated_fraction"] = round(statistics.median(evaluated), 3)
    for stage, samples in stages.items():
        figures[f"pipeline_{stage}"] = round(statistics.median(samples), 2)
    figures["pipeline_p95_ms"] = round(float(np.percentile(totals, 95)), 2)
    return figures
