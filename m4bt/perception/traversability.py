"""Traversability from the elevation map: the thesis's CNN, evaluated densely (a trous).

Network (see ``TraversabilityConfig`` and ``docs/perception.md``)
------------------------------------------------------------------
Input: a 48 x 48 patch around a cell, two channels: heights relative to the centre cell
(divided by ``height_scale_m``) and known (1) / unknown (0). Three valid 3 x 3 convolutions
(32, 64, 64) with ReLU, each followed by 2 x 2 max pooling (48 -> 46 -> 23 -> 21 -> 10 -> 8
-> 4), then FC 128 and FC 64 with ReLU and dropout 0.5, then one sigmoid output T. The
floor of the second pooling means the network reads 46 x 46 of the patch: rows and
columns i-23 .. i+22 for cell (i, j), centred on the cell to half a cell.

Heights relative to the centre cell
-----------------------------------
The first convolution's height kernels are constrained to sum to zero (the network
stores free weights and uses them minus their mean). A constant offset of the heights
then never reaches the network, so ``f(h - h_centre) = f(h)`` exactly: the per-patch
normalisation costs nothing, and the whole map can be evaluated at once, which would be
impossible if every patch subtracted its own centre before a nonlinearity.

Unknown cells
-------------
Before any patch is cut, every unknown cell of the map (and the border around it) takes
the mean of the known cells in the smallest window of ``fill_windows_cells`` that holds
one (else the mean of the whole map), so that unknown cells add no false edges; the second
channel tells the network which cells were filled. A cell that is unknown itself, or whose
48 x 48 patch has fewer than ``min_known_fraction`` known cells, gets NaN: no guess.

Dense inference
---------------
Max pooling with stride 2 becomes stride 1, and every later layer is dilated by the
product of the strides before it (2, 4, 8); FC 1 becomes a 4 x 4 convolution with
dilation 8 and FC 2 and the output 1 x 1 convolutions. The result equals evaluating
every patch on its own (:meth:`TraversabilityEstimator.infer_patches`, the reference),
up to float rounding. Training runs the same dense form (dropout there is per cell, as
in per-patch training).
"""

from __future__ import annotations

import itertools
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias
from torch import nn

from m4bt.config import TraversabilityConfig
from m4bt.perception.device import resolve_device

RUNTIMES = ("auto", "torch", "onnxruntime")
ONNX_OPSET = 17

WEIGHTS_FORMAT = "m4bt-traversability/1"
SHIPPED_WEIGHTS = "traversability_cnn.pt"
"""File name of the trained weights in ``m4bt/data``."""
INPUT_CHANNELS = 2
"""Relative height, known mask."""
KERNEL = 3
MIN_BAND_ROWS = 16
"""Fewest output rows in a band of :meth:`TraversabilityEstimator._onnx_bands`: the early layers of a
band also run on the rows around it that its cells read (45 more canvas rows than output rows), so
thinner bands cost more than they save."""


class WeightsError(ValueError):
    """A weights file is missing, unreadable, or made for another network."""


@dataclass(frozen=True)
class PatchGeometry:
    """Where a cell's patch lies and which part of it the network reads, in cells."""

    patch: int
    """Side of the patch (48)."""
    read: int
    """Side of the part the network reads (46)."""
    centre: int
    """Index of the cell in its patch (23): the patch is rows i - centre .. i - centre + patch - 1."""
    features: int
    """Side of the last feature map (4)."""

    @classmethod
    def of(cls, config: TraversabilityConfig) -> PatchGeometry:
        size, pool = config.patch_cells, config.pool_cells
        for _ in config.conv_channels:
            size = (size - (KERNEL - 1)) // pool
        if size < 1:
            raise ValueError(f"patch_cells {config.patch_cells} is too small for three conv/pool stages")
        read = size
        for _ in config.conv_channels:
            read = read * pool + (KERNEL - 1)
        return cls(patch=config.patch_cells, read=read, centre=read // 2, features=size)


def multiply_adds_per_patch(config: TraversabilityConfig) -> int:
    """Multiply-adds of one patch through the network (convolutions and FC layers)."""
    total, size, channels = 0, config.patch_cells, INPUT_CHANNELS
    for out_channels in config.conv_channels:
        size -= KERNEL - 1
        total += size * size * out_channels * channels * KERNEL * KERNEL
        size //= config.pool_cells
        channels = out_channels
    width = channels * size * size
    for units in (*config.fc_units, 1):
        total += width * units
        width = units
    return total


class TraversabilityNet(nn.Module):
    """The thesis's CNN on (B, 2, 48, 48) patches (:meth:`forward`) or on whole maps (:meth:`dense`).

    Both return logits; T = sigmoid(logit).
    """

    def __init__(self, config: TraversabilityConfig) -> None:
        super().__init__()
        self.geometry = PatchGeometry.of(config)
        self.pool = config.pool_cells
        c1, c2, c3 = config.conv_channels
        f1, f2 = config.fc_units
        self.conv1 = nn.Conv2d(INPUT_CHANNELS, c1, KERNEL)
        self.conv2 = nn.Conv2d(c1, c2, KERNEL)
        self.conv3 = nn.Conv2d(c2, c3, KERNEL)
        self.fc1 = nn.Linear(c3 * self.geometry.features**2, f1)
        self.fc2 = nn.Linear(f1, f2)
        self.out = nn.Linear(f2, 1)
        self.dropout = config.dropout

    def conv1_weight(self) -> torch.Tensor:
        """First-layer weights with each height kernel shifted to sum to zero (offset invariance)."""
        weight = self.conv1.weight
        height = weight[:, :1] - weight[:, :1].mean(dim=(2, 3), keepdim=True)
        return torch.cat([height, weight[:, 1:]], dim=1)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        """Logits (B,) of patches (B, 2, patch, patch)."""
        x = F.max_pool2d(F.relu(F.conv2d(patches, self.conv1_weight(), self.conv1.bias)), self.pool)
        x = F.max_pool2d(F.relu(self.conv2(x)), self.pool)
        x = F.max_pool2d(F.relu(self.conv3(x)), self.pool)
        x = F.dropout(F.relu(self.fc1(x.flatten(1))), self.dropout, self.training)
        x = F.dropout(F.relu(self.fc2(x)), self.dropout, self.training)
        logits: torch.Tensor = self.out(x).squeeze(1)
        return logits

    def dense(self, canvas: torch.Tensor) -> torch.Tensor:
        """Logits (B, H, W) of every cell, from canvases (B, 2, H + read - 1, W + read - 1).

        Canvas cell (r, c) is map cell (r - centre, c - centre).
        """
        pool = self.pool
        # Max and ReLU commute, so pooling first leaves ReLU fewer cells.
        x = F.conv2d(canvas, self.conv1_weight(), self.conv1.bias)
        x = F.max_pool2d(x, pool, stride=1).relu_()
        x = F.conv2d(x, self.conv2.weight, self.conv2.bias, dilation=pool)
        x = F.max_pool2d(x, pool, stride=1, dilation=pool).relu_()
        x = F.conv2d(x, self.conv3.weight, self.conv3.bias, dilation=pool**2)
        x = F.max_pool2d(x, pool, stride=1, dilation=pool**2).relu_()
        side = self.geometry.features
        fc1 = self.fc1.weight.view(self.fc1.out_features, -1, side, side)
        x = F.dropout(F.conv2d(x, fc1, self.fc1.bias, dilation=pool**3).relu_(), self.dropout, self.training)
        fc2 = self.fc2.weight[:, :, None, None]
        x = F.dropout(F.conv2d(x, fc2, self.fc2.bias).relu_(), self.dropout, self.training)
        logits: torch.Tensor = F.conv2d(x, self.out.weight[:, :, None, None], self.out.bias).squeeze(1)
        return logits


class OnnxDense:
    """:meth:`TraversabilityNet.dense` followed by the sigmoid, as an ONNX Runtime session on CPU.

    The graph is built directly from the network's weights (no export step): the same
    convolutions, dilations and poolings, with any canvas size. ``threads`` is ONNX Runtime's
    intra-op thread count: keep it at 1. With 2 (onnxruntime 1.32, this CPU, under heavy load)
    4 of about 25 sessions gave a wrong value at one cell of the test map (0.002 off), which one
    thread never did; the bench still times 2 threads. Their threads do not spin-wait between
    runs, so that they leave the CPUs to the code that runs beside them (band threads, other
    processes) at once.
    """

    def __init__(self, net: TraversabilityNet, threads: int = 1) -> None:
        import onnxruntime  # imported here: only this runtime needs it

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = onnxruntime.InferenceSession(
            _dense_graph(net), options, providers=["CPUExecutionProvider"]
        )

    def __call__(self, canvas: torch.Tensor) -> torch.Tensor:
        """T (h, w) of a canvas (1, 2, h + read - 1, w + read - 1) on CPU."""
        inputs = {"canvas": np.ascontiguousarray(canvas.numpy())}
        (traversability,) = self.session.run(["traversability"], inputs)
        return torch.from_numpy(traversability[0, 0])


def _dense_graph(net: TraversabilityNet) -> bytes:
    """The serialised ONNX model of ``net``'s dense form with a sigmoid output."""
    from onnx import TensorProto, helper, numpy_helper

    pool = net.pool
    side = net.geometry.features
    weights: dict[str, torch.Tensor | None] = {
        "w1": net.conv1_weight(),
        "b1": net.conv1.bias,
        "w2": net.conv2.weight,
        "b2": net.conv2.bias,
        "w3": net.conv3.weight,
        "b3": net.conv3.bias,
        "w4": net.fc1.weight.reshape(net.fc1.out_features, -1, side, side),
        "b4": net.fc1.bias,
        "w5": net.fc2.weight[:, :, None, None],
        "b5": net.fc2.bias,
        "w6": net.out.weight[:, :, None, None],
        "b6": net.out.bias,
    }
    initializers = []
    for name, tensor in weights.items():
        if tensor is None:
            raise ValueError(f"the network has no {name} (every layer has a bias)")
        array = tensor.detach().to("cpu", torch.float32).contiguous().numpy()
        initializers.append(numpy_helper.from_array(array, name))
    nodes = []
    x = "canvas"
    for layer in (1, 2, 3):
        dilation = pool ** (layer - 1)
        nodes.append(
            helper.make_node(
                "Conv", [x, f"w{layer}", f"b{layer}"], [f"conv{layer}"], dilations=[dilation, dilation]
            )
        )
        nodes.append(
            helper.make_node(
                "MaxPool",
                [f"conv{layer}"],
                [f"pool{layer}"],
                kernel_shape=[pool, pool],
                strides=[1, 1],
                dilations=[dilation, dilation],
            )
        )
        nodes.append(helper.make_node("Relu", [f"pool{layer}"], [f"relu{layer}"]))
        x = f"relu{layer}"
    fc_dilation = pool**3
    nodes.append(helper.make_node("Conv", [x, "w4", "b4"], ["fc1"], dilations=[fc_dilation, fc_dilation]))
    nodes.append(helper.make_node("Relu", ["fc1"], ["relu4"]))
    nodes.append(helper.make_node("Conv", ["relu4", "w5", "b5"], ["fc2"]))
    nodes.append(helper.make_node("Relu", ["fc2"], ["relu5"]))
    nodes.append(helper.make_node("Conv", ["relu5", "w6", "b6"], ["logit"]))
    nodes.append(helper.make_node("Sigmoid", ["logit"], ["traversability"]))
    graph = helper.make_graph(
        nodes,
        "traversability_dense",
        [helper.make_tensor_value_info("canvas", TensorProto.FLOAT, [1, INPUT_CHANNELS, "rows", "cols"])],
        [helper.make_tensor_value_info("traversability", TensorProto.FLOAT, [1, 1, "out_rows", "out_cols"])],
        initializer=initializers,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)])
    serialised: bytes = model.SerializeToString()
    return serialised


def resolve_runtime(runtime: str, device: torch.device) -> str:
    """'torch' or 'onnxruntime' for ``runtime`` ('auto': onnxruntime on CPU when installed)."""
    if runtime not in RUNTIMES:
        raise ValueError(f"traversability.runtime must be one of {RUNTIMES}, not {runtime!r}")
    if runtime == "onnxruntime" and device.type != "cpu":
        raise ValueError(f"traversability.runtime 'onnxruntime' runs on CPU only, not on {device}")
    if runtime == "auto":
        if device.type != "cpu":
            return "torch"
        try:
            import onnx  # noqa: F401 - only whether it is there
            import onnxruntime  # noqa: F401
        except ImportError:
            return "torch"
        return "onnxruntime"
    return runtime


@dataclass(frozen=True)
class PreparedMap:
    """A map made ready for the network (see the module docstring, "Unknown cells").

    ``canvas`` is (2, H + patch - 1, W + patch - 1): heights minus ``reference_m`` divided by
    ``height_scale_m`` with unknown cells filled, and the known mask; canvas cell
    (r, c) is map cell (r - centre, c - centre). ``usable`` (H, W) marks the cells that get a value.
    """

    canvas: torch.Tensor
    usable: torch.Tensor
    reference_m: float
    nonfinite_known: int
    """Cells marked known whose elevation was NaN or inf (treated as unknown)."""


def prepare_map(
    elevation: torch.Tensor, valid: torch.Tensor, config: TraversabilityConfig, geometry: PatchGeometry
) -> PreparedMap:
    """Fill unknown cells, pad to the canvas, normalise heights and find the usable cells."""
    if elevation.ndim != 2 or valid.shape != elevation.shape:
        raise ValueError(
            f"elevation and valid must be equal (H, W) tensors, found {tuple(elevation.shape)} "
            f"and {tuple(valid.shape)}"
        )
    if valid.dtype != torch.bool:
        raise ValueError(f"valid must be a bool tensor, found {valid.dtype}")
    if not elevation.is_floating_point():
        raise ValueError(f"elevation must be a float tensor, found {elevation.dtype}")
    elevation = elevation.to(torch.float32)
    finite = torch.isfinite(elevation)
    known = valid & finite
    nonfinite_known = int((valid & ~finite).sum())
    rows, cols = elevation.shape
    before, after = geometry.centre, geometry.patch - 1 - geometry.centre
    mask = F.pad(known.to(torch.float32), (before, after, before, after))
    heights = torch.where(known, elevation, torch.zeros_like(elevation))
    known_count = int(known.sum())
    reference = float(heights.sum() / known_count) if known_count else 0.0
    heights = F.pad(torch.where(known, heights - reference, heights), (before, after, before, after))
    filled = heights.clone()
    pending = mask < 0.5
    for window in config.fill_windows_cells:
        if not bool(pending.any()):
            break
        count = _window_sum(mask, window, window // 2)
        reachable = pending & (count > 0.5)
        mean = _window_sum(heights * mask, window, window // 2) / count.clamp(min=1.0)
        filled = torch.where(reachable, mean.to(torch.float32), filled)
        pending = pending & ~reachable
    # Still unfilled (far from every known cell): the map's mean, i.e. 0 after the reference.
    filled = torch.where(pending, torch.zeros_like(filled), filled)
    canvas = torch.stack([filled / config.height_scale_m, mask])
    known_in_patch = _window_sum(mask, geometry.patch, 0)[:rows, :cols].round_()
    usable = known & (known_in_patch >= config.min_known_fraction * geometry.patch**2)
    return PreparedMap(canvas, usable, reference, nonfinite_known)


def _window_sum(x: torch.Tensor, window: int, before: int) -> torch.Tensor:
    """Sum of ``x`` (H, W) over the ``window`` x ``window`` square that starts ``before`` cells above
    and left of each cell (zero outside), in float64 from a summed-area table; shape (H, W)."""
    rows, cols = x.shape
    after = window - 1 - before
    padded = F.pad(x.to(torch.float64), (before, after, before, after))
    table = F.pad(padded.cumsum(0).cumsum(1), (1, 0, 1, 0))
    return (
        table[window : window + rows, window : window + cols]
        - table[:rows, window : window + cols]
        - table[window : window + rows, :cols]
        + table[:rows, :cols]
    )


def shipped_weights_path() -> Path:
    """Path of the trained weights shipped in the package."""
    return Path(str(resources.files("m4bt") / "data" / SHIPPED_WEIGHTS))


def architecture_of(config: TraversabilityConfig) -> dict[str, Any]:
    """What a weights file must match to be loaded into a network built from ``config``."""
    return {
        "patch_cells": config.patch_cells,
        "conv_channels": list(config.conv_channels),
        "fc_units": list(config.fc_units),
        "pool_cells": config.pool_cells,
        "input_channels": INPUT_CHANNELS,
        "height_scale_m": config.height_scale_m,
    }


def save_weights(
    net: TraversabilityNet, config: TraversabilityConfig, path: Path, info: dict[str, Any]
) -> None:
    """Write ``net``'s weights as float16 (half the size; the network computes in float32)."""
    state = {name: tensor.detach().to("cpu", torch.float16) for name, tensor in net.state_dict().items()}
    payload = {
        "format": WEIGHTS_FORMAT,
        "architecture": architecture_of(config),
        "state_dict": state,
        "info": info,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)


def load_weights(net: TraversabilityNet, config: TraversabilityConfig, path: Path) -> dict[str, Any]:
    """Load weights saved by :func:`save_weights` into ``net`` (``weights_only=True``); return their info."""
    if not path.is_file():
        raise WeightsError(f"traversability weights not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several kinds for a damaged or foreign file
        # torch's own message suggests weights_only=False, which would run code from the file: not shown
        raise WeightsError(
            f"cannot read traversability weights {path}: a damaged file, or not a torch weights file "
            f"({type(error).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != WEIGHTS_FORMAT:
        raise WeightsError(f"{path} is not an m4bt traversability weights file ({WEIGHTS_FORMAT})")
    expected = architecture_of(config)
    if payload.get("architecture") != expected:
        raise WeightsError(
            f"{path} was trained for {payload.get('architecture')}, but the configuration asks for {expected}"
        )
    saved = payload.get("state_dict")
    if not isinstance(saved, dict) or not all(
        isinstance(name, str) and isinstance(tensor, torch.Tensor) for name, tensor in saved.items()
    ):
        raise WeightsError(f"{path} has no state_dict of named tensors")
    state = {name: tensor.to(torch.float32) for name, tensor in saved.items()}
    broken = [name for name, tensor in state.items() if not bool(torch.isfinite(tensor).all())]
    if broken:
        raise WeightsError(f"{path} holds NaN or infinite weights (in {', '.join(broken[:3])})")
    try:
        net.load_state_dict(state)
    except RuntimeError as error:
        raise WeightsError(f"{path} does not fit the network: {error}") from error
    info = payload.get("info", {})
    if not isinstance(info, dict):
        raise WeightsError(f"{path} has an 'info' that is not a mapping")
    return info


def corrected_for_prior(traversability: torch.Tensor, prior: float) -> torch.Tensor:
    """T of a model trained with both classes weighted equally (a 50 % prior) as the probability
    under the prior ``prior`` (the traversable fraction, in (0, 1)): the odds T / (1 - T) times
    prior / (1 - prior). Element-wise; 0 and 1 stay, NaN stays NaN."""
    if not 0.0 < prior < 1.0:
        raise ValueError(f"a prior must lie in (0, 1), not {prior}")
    factor = prior / (1.0 - prior)
    scaled = traversability * factor
    return scaled / (scaled + (1.0 - traversability))


class TraversabilityEstimator:
    """T in [0, 1] for every cell of an elevation map; NaN where unknown or too little is known.

    ``weights`` defaults to ``config.weights_path`` or, if that is empty, the shipped file.
    The network runs in eval mode without gradients on ``device`` (default: CUDA when
    available, else CPU); give it the map's device, so that no layer is copied. ``runtime``
    overrides ``config.runtime`` (what runs the dense network, see :func:`resolve_runtime` and
    :meth:`_dense`). The reference
    :meth:`infer_patches` always runs in torch.
    """

    def __init__(
        self,
        config: TraversabilityConfig,
        device: torch.device | str | None = None,
        weights: str | Path | None = None,
        runtime: str | None = None,
    ) -> None:
        self.config = config
        self.device = resolve_device(device)
        self.net = TraversabilityNet(config)
        path = Path(weights) if weights is not None else Path(config.weights_path or shipped_weights_path())
        self.weights_info = load_weights(self.net, config, path)
        self.weights_path = path
        self.net.to(self.device).eval()
        if self.device.type == "cpu":
            self.net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.geometry = self.net.geometry
        requested = config.runtime if runtime is None else runtime
        if config.precision == "bfloat16" and requested == "auto":
            requested = "torch"  # ONNX Runtime runs the float32 network only
        self.runtime = resolve_runtime(requested, self.device)
        """What runs the dense network: 'torch' or 'onnxruntime' (see :meth:`_dense`)."""
        if config.precision == "bfloat16" and self.runtime == "onnxruntime":
            raise ValueError("traversability.precision 'bfloat16' runs in torch, not in onnxruntime")
        self._auto_runtime = requested == "auto"
        self._onnx: list[OnnxDense] = []
        """One session per band (:meth:`_onnx_bands`), built at the first inference."""
        self._band_pool: ThreadPoolExecutor | None = None
        """Runs every band but the first, which the calling thread runs (built with the sessions)."""
        self.last_bands = 0
        """Bands of rows the last dense inference ran in (:meth:`_onnx_bands`; 0 when torch ran it)."""
        self.last_evaluated_cells = 0
        """Cells the network evaluated in the last :meth:`infer` (the box around the cells to compute)."""
        self.nonfinite_known_total = 0
        """Cells marked known whose elevation was NaN or inf, over all calls (treated as unknown)."""

    @property
    def traversable_prior(self) -> float | None:
        """The traversable fraction of the labelled cells of the maps these weights were trained
        on (``m4bt train traversability`` stores it, and weights both classes equally, so that T is
        the probability under a 50 % prior); None when the weights file does not hold it."""
        metrics = self.weights_info.get("held_out_metrics")
        prior = metrics.get("train_cells_positive_fraction") if isinstance(metrics, dict) else None
        if isinstance(prior, float) and 0.0 < prior < 1.0:
            return prior
        return None

    def _prepare(self, elevation: torch.Tensor, valid: torch.Tensor) -> PreparedMap:
        prepared = prepare_map(elevation.to(self.device), valid.to(self.device), self.config, self.geometry)
        self.nonfinite_known_total += prepared.nonfinite_known
        return prepared

    @torch.no_grad()
    def infer(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        changed: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
        wanted: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """T (H, W) float32 of the map, all cells at once (dense, a trous); NaN where unusable.

        ``elevation`` (H, W) is in metres, NaN where unknown; ``valid`` (H, W) bool marks known
        cells. The result is on the estimator's device.

        Incremental use: ``changed`` (H, W) bool marks the cells whose elevation or known state
        differs from the map that gave ``previous`` (this estimator's result on it, in the same
        cell frame). Then only the cells whose inputs can have changed (:meth:`reach_cells` around
        a changed cell) go through the network and the others keep ``previous``: the same result
        as a full inference up to float rounding. Give both or neither.

        ``wanted`` (H, W) bool, when given, marks the cells whose T the caller needs: only they go
        through the network, and the others are NaN (or keep ``previous`` where nothing they
        read changed), each needed cell's value being the one a full inference gives.
        """
        if (changed is None) != (previous is None):
            raise ValueError("changed and previous go together: give both or neither")
        prepared = self._prepare(elevation, valid)
        usable = prepared.usable
        for name, mask in (("changed", changed), ("previous", previous), ("wanted", wanted)):
            if mask is not None and mask.shape != usable.shape:
                raise ValueError(
                    f"{name} must have the map's shape {tuple(usable.shape)}, found {tuple(mask.shape)}"
                )
        if changed is not None and previous is not None:
            kept = previous.to(self.device, torch.float32)
            # A usable cell without a previous value (outside an earlier ``wanted``) is computed too.
            affected = self._affected(changed.to(self.device, torch.bool)) | torch.isnan(kept)
            result = torch.where(usable & ~affected, kept, math.nan)
            evaluate = usable & affected
        else:
            result = torch.full(usable.shape, math.nan, dtype=torch.float32, device=self.device)
            evaluate = usable
        if wanted is not None:
            evaluate = evaluate & wanted.to(self.device, torch.bool)
        self.last_evaluated_cells = 0
        used_rows, used_cols = evaluate.any(dim=1).nonzero(), evaluate.any(dim=0).nonzero()
        if used_rows.numel() == 0:
            return result
        # Only the bounding box of the cells to evaluate goes through the network (a partly seen
        # or partly changed map costs less); output cell (i, j) of a canvas cut at (r0, c0) is map
        # cell (r0 + i, c0 + j).
        r0, r1 = int(used_rows[0]), int(used_rows[-1]) + 1
        c0, c1 = int(used_cols[0]), int(used_cols[-1]) + 1
        self.last_evaluated_cells = (r1 - r0) * (c1 - c0)
        span = self.geometry.read - 1
        canvas = prepared.canvas[:, r0 : r1 + span, c0 : c1 + span][None]
        traversability = self._dense(canvas)
        box = result[r0:r1, c0:c1]
        result[r0:r1, c0:c1] = torch.where(evaluate[r0:r1, c0:c1], traversability, box)
        return result

    def _dense(self, canvas: torch.Tensor) -> torch.Tensor:
        """T (h, w) of a canvas (1, 2, h + read - 1, w + read - 1) by the chosen runtime.

        ONNX Runtime runs single-threaded sessions, one per band of rows, side by side (see
        :class:`OnnxDense` and ``TraversabilityConfig.onnx_bands``). So with 'auto', the first
        inference keeps it only when torch has one intra-op thread (what the pipeline sets on two
        cores); with more, torch's threads run the network instead.
        """
        if self.runtime == "onnxruntime" and not self._onnx:
            if self._auto_runtime and torch.get_num_threads() > 1:
                self.runtime = "torch"
            else:
                bands = self.config.onnx_bands or len(os.sched_getaffinity(0))
                self._onnx = [OnnxDense(self.net) for _ in range(bands)]
                if bands > 1:
                    self._band_pool = ThreadPoolExecutor(bands - 1, thread_name_prefix="m4bt-cnn-band")
        if self._onnx:
            return self._onnx_bands(canvas)
        self.last_bands = 0
        if self.device.type == "cpu":
            canvas = canvas.contiguous(memory_format=torch.channels_last)
        if self.config.precision == "bfloat16":
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                logits = self.net.dense(canvas)[0]
            return torch.sigmoid(logits.float())
        return torch.sigmoid(self.net.dense(canvas)[0])

    def _onnx_bands(self, canvas: torch.Tensor) -> torch.Tensor:
        """:meth:`_dense` by ONNX Runtime: the output rows in bands of at least ``MIN_BAND_ROWS``,
        band i on session i; the calling thread runs the first band and waits for the others."""
        span = self.geometry.read - 1
        rows = canvas.shape[2] - span
        bands = max(1, min(len(self._onnx), rows // MIN_BAND_ROWS))
        self.last_bands = bands
        if bands == 1 or self._band_pool is None:
            return self._onnx[0](canvas)
        edges = [round(rows * band / bands) for band in range(bands + 1)]
        pieces = [canvas[:, :, start : end + span] for start, end in itertools.pairwise(edges)]
        others = [
            self._band_pool.submit(session, piece)
            for session, piece in zip(self._onnx[1:bands], pieces[1:], strict=True)
        ]
        first = self._onnx[0](pieces[0])
        return torch.cat([first, *(future.result() for future in others)])

    def reach_cells(self) -> tuple[int, int]:
        """How far a cell's inputs reach: (before, after) in cells, the same along rows and columns.

        T of cell i depends on cells i - before .. i + after only: the 46 cells the network
        reads, each of which, when unknown, is filled from the largest fill window around it;
        and the 48 x 48 patch whose known count decides whether the cell is usable. The map's
        mean height, which every height is taken relative to, does not count: a constant
        offset never reaches the network (see the module docstring).
        """
        geometry = self.geometry
        fill = max(self.config.fill_windows_cells, default=1)
        before = geometry.centre + fill // 2
        read_after = geometry.read - 1 - geometry.centre + fill - 1 - fill // 2
        after = max(read_after, geometry.patch - 1 - geometry.centre)
        return before, after

    def _affected(self, changed: torch.Tensor) -> torch.Tensor:
        """Cells (H, W) whose result can differ because a cell in ``changed`` (H, W) changed."""
        before, after = self.reach_cells()
        # Cell i is affected when a changed cell lies in i - before .. i + after.
        return _window_sum(changed.to(torch.float32), before + after + 1, before) > 0.5

    @torch.no_grad()
    def infer_patches(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        cells: torch.Tensor | None = None,
        batch_size: int = 256,
    ) -> torch.Tensor:
        """The reference: T (H, W) by cutting each cell's 48 x 48 patch, subtracting its centre
        height and running the patch network in batches.

        ``cells`` (K, 2) long (row, col) limits the evaluation to those cells (the others
        are NaN), e.g. to time a sample; unusable cells are NaN as in :meth:`infer`.
        """
        prepared = self._prepare(elevation, valid)
        rows, cols = prepared.usable.shape
        result = torch.full((rows, cols), math.nan, dtype=torch.float32, device=self.device)
        if cells is None:
            targets = prepared.usable.nonzero()
        else:
            targets = cells.to(self.device, torch.long).reshape(-1, 2)
            if targets.numel() and not (
                bool((targets >= 0).all())
                and bool((targets[:, 0] < rows).all())
                and bool((targets[:, 1] < cols).all())
            ):
                raise ValueError(f"cells must lie inside the {rows} x {cols} map")
            targets = targets[prepared.usable[targets[:, 0], targets[:, 1]]]
        offsets = torch.arange(self.geometry.patch, device=self.device)
        centre = self.geometry.centre
        for start in range(0, targets.shape[0], batch_size):
            batch = targets[start : start + batch_size]
            patch_rows = (batch[:, 0, None] + offsets)[:, :, None]
            patch_cols = (batch[:, 1, None] + offsets)[:, None, :]
            patches = prepared.canvas[:, patch_rows, patch_cols].permute(1, 0, 2, 3).contiguous()
            # Heights relative to the centre cell (the network ignores the offset anyway).
            patches[:, 0] -= patches[:, 0, centre, centre, None, None]
            result[batch[:, 0], batch[:, 1]] = torch.sigmoid(self.net(patches))
        return result
