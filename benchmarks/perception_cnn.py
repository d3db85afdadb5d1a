"""Traversability CNN figures, merged into ``m4bt bench perception``: dense versus patch by patch.

The map is a simulated one: a random training-recipe terrain scanned by the simulated
MID-360 from a driving robot and fused by the elevation map, so it has the holes and
shadows of a real map. ``cnn_dense_ms`` is the median of whole ``infer`` calls (unknown
fill, normalisation, network, NaN policy) on the full 125 x 125 map. ``cnn_patch_ms`` is
the reference ``infer_patches`` on every usable cell of the same map, in batches, timed
once (or, with ``--cnn-patch-sample K``, on K random cells and extrapolated; then
``cnn_patch_extrapolated`` is true). The error compares the two on every cell the
reference evaluated.

``cnn_dense_loaded_ms`` repeats ``cnn_dense_ms`` while a busy process of the bench's own
spins on the last CPU. ``cnn_network_ms`` (and ``cnn_network_loaded_ms``) time the network
alone on the map's canvas in every way tried, called in turn: torch with NCHW or channels-last
tensors and ONNX Runtime, each with 1 and 2 threads, ONNX Runtime in 2 and 3 bands of rows
(one single-threaded session each, ``traversability.onnx_bands``), and torch channels-last on one
thread under bfloat16 autocast (``..._bfloat16``, not exact); ``..._pinned`` runs with this
process held to the first CPU. The estimator runs the ones chosen in ``m4bt/config.py``
(``traversability.runtime`` and ``onnx_bands``, ``perception.torch_threads``), reported as
``cnn_runtime``, ``cnn_bands`` (0: torch) and ``cnn_threads``.

The reduced-precision variant (``traversability.precision: bfloat16``) beside the exact one:
``cnn_bf16_dense_ms`` (the same whole ``infer`` calls, alternating with exact ones, so both see the
same machine), ``cnn_bf16_max_abs_err`` (its largest difference from the exact T on the bench
map), and the held-out ROC-AUC of both against the capability labels on the training's held-out
terrains (``--cnn-held-out-maps``, as ``m4bt train traversability`` evaluates):
``cnn_roc_auc_held_out``, ``cnn_bf16_roc_auc_held_out`` and ``cnn_bf16_roc_auc_delta`` (the
variant's minus the exact one's; the issue allows 0.005 either way). On the same terrains, how
well the exact network's T reads as a probability, as it is and corrected to its training prior
as the pipeline writes the costmap (``perception.prior_correction``): ``cnn_brier_held_out``,
``cnn_calibration_error_held_out``, ``cnn_accuracy_at_0_5_held_out`` and their ``cnn_corrected_``
twins, with ``cloth_corrected_fraction_below_0_4_held_out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from benchmarks.common import busy_process, interleaved_medians, median_ms
from m4bt.config import M4Config
from m4bt.learning.training import evaluate, simulate_map, terrain_seeds
from m4bt.perception.device import resolve_device
from m4bt.perception.pipeline import perception_threads
from m4bt.perception.traversability import (
    OnnxDense,
    TraversabilityEstimator,
    TraversabilityNet,
    multiply_adds_per_patch,
    resolve_runtime,
)
from m4bt.sim.terrain import HELD_OUT_RECIPE, TerrainRecipe


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cnn-repeats", type=int, default=30, help="timed dense inferences")
    parser.add_argument(
        "--cnn-patch-sample",
        type=int,
        default=0,
        help="cells evaluated patch by patch (0: every usable cell, no extrapolation)",
    )
    parser.add_argument("--cnn-batch", type=int, default=256, help="patches per batch of the reference")
    parser.add_argument("--cnn-terrain-seed", type=int, default=7, help="seed of the benchmark terrain")
    parser.add_argument(
        "--cnn-variant-repeats", type=int, default=8, help="timed calls of each way to run the network"
    )
    parser.add_argument(
        "--cnn-held-out-maps",
        type=int,
        default=40,
        help="held-out terrains for the ROC-AUC of the exact and the bfloat16 network",
    )


def cnn_figures(args: argparse.Namespace) -> dict[str, Any]:
    """Dense and patch-by-patch inference times on one simulated map, their ratio and difference."""
    config = M4Config()
    device = resolve_device(getattr(args, "device", None) or config.perception.device)
    sample = simulate_map(args.cnn_terrain_seed, TerrainRecipe(), config)
    threads = getattr(args, "torch_threads", None) or perception_threads(config.perception.torch_threads)
    torch.set_num_threads(threads)
    estimator = TraversabilityEstimator(config.traversability, device=device)
    elevation, valid = sample.elevation.to(device), sample.valid.to(device)

    def dense() -> torch.Tensor:
        result = estimator.infer(elevation, valid)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return result

    dense_ms = median_ms(dense, repeats=args.cnn_repeats, warmup=3)
    with busy_process():
        dense_loaded_ms = median_ms(dense, repeats=args.cnn_repeats, warmup=3)
    network_ms: dict[str, float] = {}
    network_loaded_ms: dict[str, float] = {}
    if device.type == "cpu":
        network_ms, network_loaded_ms = _network_variants(estimator, elevation, valid, args)
    torch.set_num_threads(threads)
    traversability = dense()
    usable = ~torch.isnan(traversability)
    usable_cells = usable.nonzero()
    extrapolated = 0 < args.cnn_patch_sample < usable_cells.shape[0]
    if extrapolated:
        rng = np.random.default_rng(args.cnn_terrain_seed)
        chosen = torch.from_numpy(rng.choice(usable_cells.shape[0], args.cnn_patch_sample, replace=False))
        cells = usable_cells[chosen.to(usable_cells.device)]
    else:
        cells = usable_cells

    def patches(subset: torch.Tensor) -> tuple[torch.Tensor, float]:
        start = time.perf_counter()
        result = estimator.infer_patches(elevation, valid, subset, batch_size=args.cnn_batch)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return result, (time.perf_counter() - start) * 1e3

    patches(cells[: args.cnn_batch])  # warm-up
    _, preparation_ms = patches(cells[:0])
    reference, sample_ms = patches(cells)
    patch_ms = preparation_ms + (sample_ms - preparation_ms) * usable_cells.shape[0] / max(cells.shape[0], 1)
    rows, cols = cells[:, 0], cells[:, 1]
    error = float((traversability[rows, cols] - reference[rows, cols]).abs().max()) if cells.numel() else 0.0
    return {
        "cnn_device": str(device),
        "cnn_map_cells": int(traversability.numel()),
        "cnn_usable_cells": int(usable_cells.shape[0]),
        "cnn_multiply_adds_per_patch": multiply_adds_per_patch(config.traversability),
        "cnn_runtime": estimator.runtime,
        "cnn_threads": threads,
        "cnn_bands": estimator.last_bands,
        "cnn_dense_ms": round(dense_ms, 2),
        "cnn_dense_loaded_ms": round(dense_loaded_ms, 2),
        "cnn_network_ms": network_ms,
        "cnn_network_loaded_ms": network_loaded_ms,
        "cnn_patch_ms": round(patch_ms, 1),
        "cnn_patch_cells_timed": int(cells.shape[0]),
        "cnn_patch_extrapolated": extrapolated,
        "cnn_speedup": round(patch_ms / dense_ms, 1),
        "cnn_dense_vs_patch_max_abs_err": error,
        **_bfloat16_figures(config, estimator, elevation, valid, traversability, args),
    }


def _bfloat16_figures(
    config: M4Config,
    exact: TraversabilityEstimator,
    elevation: torch.Tensor,
    valid: torch.Tensor,
    exact_result: torch.Tensor,
    args: argparse.Namespace,
) -> dict[str, Any]:
    """The bfloat16 variant beside the exact network: its time, its largest difference on the
    bench map, and the held-out ROC-AUC of both (see the module docstring)."""
    reduced_config = dataclasses.replace(config.traversability, precision="bfloat16")
    reduced = TraversabilityEstimator(reduced_config, device=exact.device, weights=exact.weights_path)
    times = interleaved_medians(
        {"exact": lambda: exact.infer(elevation, valid), "bfloat16": lambda: reduced.infer(elevation, valid)},
        args.cnn_variant_repeats,
    )
    difference = (reduced.infer(elevation, valid) - exact_result).abs()
    seeds = terrain_seeds(config.traversability.training, held_out=True, count=args.cnn_held_out_maps)
    held_out = [simulate_map(seed, HELD_OUT_RECIPE, config) for seed in seeds]
    exact_figures = evaluate(exact, held_out, exact.traversable_prior)
    exact_auc = exact_figures["cnn_roc_auc"]
    reduced_auc = evaluate(reduced, held_out)["cnn_roc_auc"]
    return {
        "cnn_bf16_dense_ms": round(times["bfloat16"], 2),
        "cnn_bf16_exact_alternating_ms": round(times["exact"], 2),
        "cnn_bf16_max_abs_err": round(float(torch.nan_to_num(difference).max()), 5),
        "cnn_held_out_maps": len(held_out),
        "cnn_roc_auc_held_out": round(exact_auc, 5),
        "cnn_bf16_roc_auc_held_out": round(reduced_auc, 5),
        "cnn_bf16_roc_auc_delta": round(reduced_auc - exact_auc, 5),
        **{
            f"{name}_held_out": round(exact_figures[name], 5)
            for name in CALIBRATION_FIGURES
            if name in exact_figures
        },
    }


CALIBRATION_FIGURES = (
    "cnn_brier",
    "cnn_calibration_error",
    "cnn_accuracy_at_0_5",
    "cnn_corrected_brier",
    "cnn_corrected_calibration_error",
    "cnn_corrected_accuracy_at_0_5",
    "cloth_corrected_fraction_below_0_4",
)
"""The exact network's held-out calibration, of its own T and of T corrected to its training prior
(``m4bt.learning.training.evaluate``), reported with ``_held_out`` appended."""


def _network_variants(
    estimator: TraversabilityEstimator, elevation: torch.Tensor, valid: torch.Tensor, args: argparse.Namespace
) -> tuple[dict[str, float], dict[str, float]]:
    """Milliseconds of the network alone on the map's usable box, every way tried, quiet and loaded."""
    net = estimator.net
    prepared = estimator._prepare(elevation, valid)
    rows, cols = prepared.usable.any(dim=1).nonzero(), prepared.usable.any(dim=0).nonzero()
    span = estimator.geometry.read - 1
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1 + span, int(cols[0]), int(cols[-1]) + 1 + span
    nchw = prepared.canvas[:, r0:r1, c0:c1][None].contiguous()
    channels_last = nchw.contiguous(memory_format=torch.channels_last)
    net_nchw = TraversabilityNet(estimator.config).eval()
    net_nchw.load_state_dict(net.state_dict())
    onnx_available = resolve_runtime("auto", torch.device("cpu")) == "onnxruntime"

    def with_threads(count: int, function: Callable[[], object]) -> Callable[[], object]:
        def run() -> object:
            torch.set_num_threads(count)
            return function()

        return run

    def pinned(function: Callable[[], object]) -> Callable[[], object]:
        def run() -> object:
            allowed = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {min(allowed)})
            try:
                return function()
            finally:
                os.sched_setaffinity(0, allowed)

        return run

    variants: dict[str, Callable[[], object]] = {}
    with torch.no_grad():
        for count in (1, 2):
            variants[f"torch_nchw_{count}t"] = with_threads(count, lambda: net_nchw.dense(nchw))
            variants[f"torch_channels_last_{count}t"] = with_threads(count, lambda: net.dense(channels_last))
            if onnx_available:
                session = OnnxDense(net, count)
                variants[f"onnxruntime_{count}t"] = with_threads(count, functools.partial(session, nchw))
        if onnx_available:
            for bands in (2, 3):
                config = dataclasses.replace(estimator.config, onnx_bands=bands)
                banded = TraversabilityEstimator(
                    config, device="cpu", weights=estimator.weights_path, runtime="onnxruntime"
                )
                run_banded = functools.partial(banded._dense, nchw)
                variants[f"onnxruntime_{bands}bands"] = with_threads(1, run_banded)
        reduced = TraversabilityEstimator(
            dataclasses.replace(estimator.config, precision="bfloat16"),
            device="cpu",
            weights=estimator.weights_path,
        )
        variants["torch_channels_last_1t_bfloat16"] = with_threads(1, functools.partial(reduced._dense, nchw))
        variants["torch_channels_last_1t_pinned"] = pinned(variants["torch_channels_last_1t"])
        if onnx_available:
            variants["onnxruntime_1t_pinned"] = pinned(variants["onnxruntime_1t"])
        quiet = interleaved_medians(variants, args.cnn_variant_repeats)
        with busy_process():
            loaded = interleaved_medians(variants, args.cnn_variant_repeats)
    return (
        {name: round(ms, 2) for name, ms in quiet.items()},
        {name: round(ms, 2) for name, ms in loaded.items()},
    )
