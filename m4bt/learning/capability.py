"""What M4 can drive over in ground mode: the capability model behind the CNN's labels.

The robot stands on a cell when it is centred there, in any heading: its footprint is a
disc of radius ``track_width_m / 2 + footprint_margin_m`` (0.285 m with the 0.47 m track).
The cell is traversable when, under that footprint,

- **steps**: no edge (a height change within ``step_run_m``) is higher than the step limit,
  the lower of ``step_limit_m`` (what a wheel climbs, about its 0.076 m radius) and the
  0.15 m ground clearance; a gap's rim is such an edge;
- **slope**: the least-squares plane of the heights is no steeper than ``slope_limit_rad``;
- **roughness**: the RMS of the heights about that plane is at most ``roughness_limit_m``
  (anything that would stand above the clearance under the body also fails here or as
  a step);
- **loose covering**: no cell is cloth, on which wheels slip and which they wind up.

:func:`capability_labels` applies these rules to the true terrain (the simulator's ground
truth); :func:`geometric_baseline` applies the geometric ones to a fused elevation map, the
plain baseline that the CNN is measured against. Rules are local: a wide flat box top is
traversable in itself, but the ring of untraversable cells around it keeps a planner off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage, signal

from m4bt.perception.steps import CapabilityLimits, disc
from m4bt.sim.terrain import Material, Terrain


@dataclass(frozen=True)
class CapabilityLabels:
    """The rules evaluated at every cell of a terrain grid (same shape and geometry)."""

    terrain: Terrain
    defined: npt.NDArray[np.bool_]
    """The footprint lies inside the terrain."""
    step: npt.NDArray[np.bool_]
    """An edge above the step limit lies under the footprint."""
    slope: npt.NDArray[np.bool_]
    roughness: npt.NDArray[np.bool_]
    loose_cover: npt.NDArray[np.bool_]
    slope_rad: npt.NDArray[np.float64]
    roughness_m: npt.NDArray[np.float64]

    @property
    def traversable(self) -> npt.NDArray[np.bool_]:
        result: npt.NDArray[np.bool_] = self.defined & ~(
            self.step | self.slope | self.roughness | self.loose_cover
        )
        return result

    def at(self, x: npt.ArrayLike, y: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Labels at the points (x, y): 1 traversable, 0 not, NaN where undefined or outside."""
        row, col, inside = self.terrain.cell_index(x, y)
        defined = inside & self.defined[row, col]
        labels = np.where(self.traversable[row, col], 1.0, 0.0)
        return np.where(defined, labels, np.nan).astype(np.float32)


def capability_labels(terrain: Terrain, limits: CapabilityLimits) -> CapabilityLabels:
    """Evaluate the capability rules at every terrain cell from the true heights and materials."""
    res = terrain.resolution_m
    height = terrain.height_m.astype(np.float64)
    footprint = disc(limits.footprint_radius_m, res)
    half = footprint.shape[0] // 2
    defined = np.zeros(height.shape, dtype=bool)
    defined[half : height.shape[0] - half, half : height.shape[1] - half] = True

    run_cells = max(2, round(limits.step_run_m / res) + 1)
    edge = ndimage.maximum_filter(height, size=run_cells) - ndimage.minimum_filter(height, size=run_cells)
    step = within(edge > limits.step_limit_m, limits.footprint_radius_m, res)
    loose_cover = within(terrain.material == Material.CLOTH, limits.footprint_radius_m, res)

    # Plane fit over the full disc: its odd moments vanish, so the fit separates per axis.
    offsets = (np.arange(footprint.shape[0]) - half) * res
    u = np.broadcast_to(offsets[None, :], footprint.shape)
    v = np.broadcast_to(offsets[:, None], footprint.shape)
    count = footprint.sum()
    second = (footprint * u**2).sum()
    mean = signal.fftconvolve(height, footprint, mode="same") / count
    grad_x = signal.fftconvolve(height, (footprint * u)[::-1, ::-1], mode="same") / second
    grad_y = signal.fftconvolve(height, (footprint * v)[::-1, ::-1], mode="same") / second
    mean_square = signal.fftconvolve(height**2, footprint, mode="same") / count
    variance = mean_square - mean**2 - (grad_x**2 + grad_y**2) * second / count
    roughness_m = np.sqrt(np.clip(variance, 0.0, None))
    slope_rad = np.arctan(np.hypot(grad_x, grad_y))
    return CapabilityLabels(
        terrain=terrain,
        defined=defined,
        step=step,
        slope=slope_rad > limits.slope_limit_rad,
        roughness=roughness_m > limits.roughness_limit_m,
        loose_cover=loose_cover,
        slope_rad=slope_rad,
        roughness_m=roughness_m,
    )


def within(mask: npt.NDArray[np.bool_], radius_m: float, resolution_m: float) -> npt.NDArray[np.bool_]:
    """Cells whose centre lies within ``radius_m`` of a cell of ``mask``."""
    if not mask.any():
        return np.zeros_like(mask)
    distance: npt.NDArray[np.float64] = ndimage.distance_transform_edt(~mask) * resolution_m
    return distance <= radius_m + 1e-9


def geometric_baseline(
    elevation: npt.NDArray[np.floating],
    valid: npt.NDArray[np.bool_],
    resolution_m: float,
    limits: CapabilityLimits,
) -> npt.NDArray[np.float64]:
    """The plain baseline on a fused map: how far each cell is past the geometric limits.

    The score is the largest of step / step limit, slope / slope limit and roughness /
    roughness limit, over the known cells of the footprint (a plane fitted to them); above 1
    the thresholds call the cell untraversable. NaN where the cell is unknown or fewer than
    three footprint cells are known. It cannot see a cloth's material.
    """
    known = valid & np.isfinite(elevation)
    z = np.where(known, elevation, 0.0).astype(np.float64)
    weight = known.astype(np.float64)
    footprint = disc(limits.footprint_radius_m, resolution_m)
    half = footprint.shape[0] // 2
    offsets = (np.arange(footprint.shape[0]) - half) * resolution_m
    u = np.broadcast_to(offsets[None, :], footprint.shape)
    v = np.broadcast_to(offsets[:, None], footprint.shape)

    def window(x: npt.NDArray[np.float64], kernel: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        # Correlation: sum over the footprint of x(cell + offset) * kernel(offset).
        result: npt.NDArray[np.float64] = signal.fftconvolve(x, kernel[::-1, ::-1], mode="same")
        return result

    terms = {
        "n": window(weight, footprint),
        "u": window(weight, footprint * u),
        "v": window(weight, footprint * v),
        "uu": window(weight, footprint * u * u),
        "uv": window(weight, footprint * u * v),
        "vv": window(weight, footprint * v * v),
        "z": window(z, footprint),
        "uz": window(z, footprint * u),
        "vz": window(z, footprint * v),
        "zz": window(z * z, footprint),
    }
    normal = np.stack(
        [
            np.stack([terms["n"], terms["u"], terms["v"]], -1),
            np.stack([terms["u"], terms["uu"], terms["uv"]], -1),
            np.stack([terms["v"], terms["uv"], terms["vv"]], -1),
        ],
        -2,
    )
    rhs = np.stack([terms["z"], terms["uz"], terms["vz"]], -1)
    solvable = known & (terms["n"] >= 3.0 - 1e-6) & (np.abs(np.linalg.det(normal)) > 1e-12)
    normal[~solvable] = np.eye(3)
    rhs[~solvable] = 0.0
    coefficients = np.linalg.solve(normal, rhs[..., None])[..., 0]
    residual = terms["zz"] - (coefficients * rhs).sum(-1)
    roughness = np.sqrt(np.clip(residual, 0.0, None) / np.maximum(terms["n"], 1.0))
    slope = np.arctan(np.hypot(coefficients[..., 1], coefficients[..., 2]))

    lowest = ndimage.minimum_filter(np.where(known, z, np.inf), size=3)
    highest = ndimage.maximum_filter(np.where(known, z, -np.inf), size=3)
    edge = np.where(known, highest - lowest, 0.0)
    step = ndimage.maximum_filter(edge, footprint=footprint.astype(bool), mode="constant", cval=0.0)

    score = np.maximum.reduce(
        [step / limits.step_limit_m, slope / limits.slope_limit_rad, roughness / limits.roughness_limit_m]
    )
    return np.where(solvable, score, np.nan)
