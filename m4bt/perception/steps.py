"""The step rule where the traversability model abstains.

The CNN gives no T (NaN) at a known cell whose 48 x 48 patch is less than
``traversability.min_known_fraction`` known. At a wall with nothing seen behind it (the
world's edge, a room's wall) the patch of every cell on the wall reaches about 0.96 m past it
into unseen ground, so the wall's own cells stay unjudged although the elevation map knows
them: the costmap then knows the wall only by the band in front of it, and where that band is
thin the obstacle's edge is a guess (``docs/perception.md``).

:func:`judge_steps_where_unjudged` applies the capability model's step rule there, from the
known heights alone: an unjudged known cell whose label disc (``CapabilityLimits.footprint_radius_m``,
0.285 m) holds an edge higher than the step limit is not traversable (T = 0), as its label
would be. It only ever adds T = 0 where the model gave nothing; every other cell keeps the
model's value, and an unjudged cell with no step in reach stays NaN (the rule cannot see
slope, roughness or cloth, so it never calls a cell traversable).

:class:`CapabilityLimits` (the capability model's numbers, resolved from the configuration) and
:func:`disc` (the label disc as a kernel) live here, below both users: this rule and the labels
of :mod:`m4bt.learning.capability`, so that the two judge a step by the same limit and disc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias

from m4bt.config import CapabilityConfig


@dataclass(frozen=True)
class CapabilityLimits:
    """The numbers of the rules, resolved from the configuration."""

    footprint_radius_m: float
    step_limit_m: float
    step_run_m: float
    slope_limit_rad: float
    roughness_limit_m: float

    @classmethod
    def of(
        cls, config: CapabilityConfig, track_width_m: float, ground_clearance_m: float
    ) -> CapabilityLimits:
        return cls(
            footprint_radius_m=track_width_m / 2.0 + config.footprint_margin_m,
            step_limit_m=min(config.step_limit_m, ground_clearance_m),
            step_run_m=config.step_run_m,
            slope_limit_rad=config.slope_limit_rad,
            roughness_limit_m=config.roughness_limit_m,
        )


def disc(radius_m: float, resolution_m: float) -> npt.NDArray[np.float64]:
    """A (2k+1, 2k+1) kernel of ones on the cells whose centres lie within ``radius_m`` of the middle."""
    half = math.floor(radius_m / resolution_m)
    offsets = np.arange(-half, half + 1) * resolution_m
    return (np.hypot(offsets[:, None], offsets[None, :]) <= radius_m + 1e-9).astype(np.float64)


def judge_steps_where_unjudged(
    traversability: torch.Tensor,
    elevation: torch.Tensor,
    valid: torch.Tensor,
    resolution_m: float,
    limits: CapabilityLimits,
    wanted: torch.Tensor | None = None,
) -> tuple[torch.Tensor, int]:
    """``traversability`` (H, W; NaN unjudged) with T = 0 at the known unjudged cells (within
    ``wanted`` when given) whose label disc (``limits.footprint_radius_m``) reaches a step: a known
    cell whose 3 x 3 neighbourhood of known heights spans more than ``limits.step_limit_m`` (m).
    Returns the layer (a new tensor when a cell changed, else the one given) and the number of
    cells set to 0. A layer of another shape than the map is a ValueError."""
    if traversability.shape != elevation.shape:
        raise ValueError(
            f"traversability must have the map's shape {tuple(elevation.shape)}, "
            f"not {tuple(traversability.shape)}"
        )
    known = valid & torch.isfinite(elevation)
    unjudged = known & torch.isnan(traversability)
    if wanted is not None:
        unjudged &= wanted
    if not bool(unjudged.any()):
        return traversability, 0
    heights = elevation.to(torch.float32)[None, None]
    mask = known[None, None]
    highest = F.max_pool2d(torch.where(mask, heights, -math.inf), 3, stride=1, padding=1)
    lowest = -F.max_pool2d(torch.where(mask, -heights, -math.inf), 3, stride=1, padding=1)
    step = known & ((highest - lowest)[0, 0] > limits.step_limit_m)
    if not bool(step.any()):
        return traversability, 0
    kernel = torch.as_tensor(disc(limits.footprint_radius_m, resolution_m), dtype=torch.float32)
    reach = kernel.shape[0] // 2
    near_step = (
        F.conv2d(step.to(torch.float32)[None, None], kernel.to(elevation.device)[None, None], padding=reach)[
            0, 0
        ]
        > 0.5
    )
    judged = unjudged & near_step
    count = int(judged.sum())
    if count == 0:
        return traversability, 0
    return torch.where(judged, torch.zeros_like(traversability), traversability), count
