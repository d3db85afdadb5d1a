"""Robot-centric 2.5D elevation map with per-cell Kalman fusion (after Miki et al. 2022).

Frames and geometry
-------------------
Points arrive in the *level* frame of the robot's pose (:class:`~m4bt.hardware.interfaces.PointCloudFrame`:
at the pose's x, y and yaw, z up along gravity from the map's zero, so already turned by the
body's roll and pitch), with the sensor origin in the same frame. The pose is planar (map
frame), so a point maps to the map frame by ``x_map = x + cos(yaw) px - sin(yaw) py``,
``y_map = y + sin(yaw) px + cos(yaw) py`` and ``z_map = pz``. The height band and the ground
under the robot are taken from the frame's ``ground_z_m``. [!] Points in the tilted body frame
instead put the floor 5-10 cm too low 2 m away at a pitch of 1.5-3 degrees (a wheel on a
plank), which the network reads as a drop: phantom obstacles across free corridors.

The map is a square of ``n`` x ``n`` cells on a world-fixed lattice (cell edges at whole
multiples of the resolution), row = y and column = x from the lower-left corner, like
:class:`m4bt.types.CostGrid`. It follows the robot by whole cells, so that the robot's cell
is the centre cell; shifting rolls every layer (no resampling blur), and the cells that
come into view are unknown.

Fusion of one scan
------------------
1. Points that are NaN or inf, closer than ``min_point_distance_m`` to the sensor, outside
   the map or outside the height band are dropped and counted.
2. Each remaining point has variance ``sigma_p^2 = alpha_d d^2`` (d: sensor-to-point
   distance). In a known cell it is an outlier when
   ``|z - h| / sqrt(sigma_h^2 + sigma_p^2) > mahalanobis_threshold``, with h and sigma_h^2
   the cell's state before the scan.
3. The inliers of a cell are fused in information form:
   ``1/sigma^2+ = 1/sigma^2- + sum 1/sigma_p^2`` and
   ``h+ = sigma^2+ (h-/sigma^2- + sum z/sigma_p^2)``, which equals sequential per-point
   Kalman updates in any order. An unknown cell has no prior (precision 0), so its first
   observation initialises it.
4. Then each outlier adds ``outlier_variance_m2`` to its cell's variance, so that a real
   change widens the gate and wins within a few scans.

Time-based inflation ``sigma^2 += sigma_t^2 dt`` runs at ``variance_inflation_rate_hz`` by
scan stamps, before the scan is fused. A scan whose stamp is not after the previous one,
or whose pose or sensor origin is not finite, is rejected and counted.

On CPU the per-point pass runs as a compiled numba kernel writing into the torch layers'
memory (torch's per-operation overhead dominates at 20,000 points); on CUDA it runs as
torch scatter operations. Both give the same result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
import torch

from m4bt.config import ElevationMapConfig
from m4bt.perception.device import resolve_device
from m4bt.types import Pose2D

ROBOT_GROUND_RING_M = 0.2
"""Width (m) of the ring of mapped cells round the robot's ground disc that its height is
taken from."""
ROBOT_GROUND_RING_CELLS = 12
"""Fewest mapped ring cells, after the outliers, for a plane; fewer: the frame's ``ground_z_m``."""
ROBOT_GROUND_INLIER_M = 0.05
"""Ring cells farther than this (m) from the ring's median height (an obstacle's side, a drop)
are left out of the plane."""


def _ring_plane(
    dx_m: npt.NDArray[np.float64], dy_m: npt.NDArray[np.float64], height_m: npt.NDArray[np.float64]
) -> tuple[float, float, float] | None:
    """Least-squares plane z = a + b dx + c dy (m, offsets from the robot's centre) through the
    ring cells within ``ROBOT_GROUND_INLIER_M`` of their median height; None when fewer than
    ``ROBOT_GROUND_RING_CELLS`` remain."""
    if len(height_m) < ROBOT_GROUND_RING_CELLS:
        return None
    inlier = np.abs(height_m - np.median(height_m)) <= ROBOT_GROUND_INLIER_M
    if int(inlier.sum()) < ROBOT_GROUND_RING_CELLS:
        return None
    design = np.stack([np.ones(int(inlier.sum())), dx_m[inlier], dy_m[inlier]], axis=1)
    (a, b, c), *_ = np.linalg.lstsq(design, height_m[inlier], rcond=None)
    return float(a), float(b), float(c)


@dataclass(frozen=True)
class ScanStats:
    """What happened to one scan (or, summed, to all scans). Every point lands in one count.

    ``received`` = ``subsampled + dropped_* + outliers + fused``.
    """

    scans: int = 0
    """Scans offered (1 for one scan)."""
    rejected_stamp: int = 0
    """Scans dropped because their stamp was not after the previous accepted one, or not finite."""
    rejected_pose: int = 0
    """Scans dropped because the pose or the sensor origin had NaN or inf."""
    received: int = 0
    """Points offered (of rejected scans too)."""
    subsampled: int = 0
    """Points cut by the per-scan cap ``max_points_per_scan``."""
    dropped_rejected_scan: int = 0
    """Points of rejected scans."""
    dropped_nonfinite: int = 0
    """Points with NaN or inf."""
    dropped_voxel: int = 0
    """Points merged into another by the voxel filter."""
    dropped_too_close: int = 0
    """Points closer than ``min_point_distance_m`` to the sensor."""
    dropped_out_of_map: int = 0
    """Points outside the map's square."""
    dropped_height_band: int = 0
    """Points outside [min_height_m, max_height_m]."""
    outliers: int = 0
    """Points rejected by the Mahalanobis gate (each inflates its cell's variance)."""
    fused: int = 0
    """Points fused into the map."""
    cells_updated: int = 0
    """Cells that received at least one inlier or outlier."""
    variance_inflations: int = 0
    """Time-based variance inflations applied."""
    recentred: int = 0
    """Scans that shifted the map by at least one cell."""

    def __add__(self, other: ScanStats) -> ScanStats:
        return ScanStats(
            **{f.name: getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)}
        )


@dataclass(frozen=True)
class ElevationLayers:
    """A copy of the map's layers as numpy arrays (H, W), safe to keep and to read from any thread.

    Unknown cells are NaN in ``elevation_m``, ``variance_m2``, ``traversability`` and
    ``last_update_s``; ``valid`` is True where the elevation is known. Cell (r, c) has its
    centre at ``(origin_x_m + (c + 0.5) resolution_m, origin_y_m + (r + 0.5) resolution_m)``.
    """

    elevation_m: npt.NDArray[np.float32]
    variance_m2: npt.NDArray[np.float32]
    traversability: npt.NDArray[np.float32]
    last_update_s: npt.NDArray[np.float64]
    valid: npt.NDArray[np.bool_]
    origin_x_m: float
    origin_y_m: float
    resolution_m: float
    stamp_s: float


class ElevationMap:
    """Robot-centric elevation map; layers are torch tensors (H, W) on ``device``.

    Layers: ``elevation`` (m), ``variance`` (m^2), ``traversability`` (0..1, written by the
    traversability estimator through :meth:`set_traversability`) and ``last_update_s``
    (scan stamp); NaN where unknown. ``valid`` is True where the elevation is known.
    """

    def __init__(self, config: ElevationMapConfig, device: torch.device | str | None = None) -> None:
        self.config = config
        self.device = resolve_device(device)
        backend = config.fusion_backend
        if backend == "auto":
            backend = "numba" if self.device.type == "cpu" else "torch"
        if backend == "numba" and self.device.type != "cpu":
            raise ValueError("fusion_backend 'numba' runs only on CPU maps")
        self.fusion_backend = backend
        self.cells = round(config.length_m / config.resolution_m)
        self.resolution_m = config.resolution_m
        n = self.cells
        # elevation, variance, traversability; float32 like the CNN's input.
        self._layers = torch.full((3, n, n), math.nan, dtype=torch.float32, device=self.device)
        # Scan stamps need float64 (epoch seconds lose whole minutes in float32).
        self._last_update = torch.full((n, n), math.nan, dtype=torch.float64, device=self.device)
        # Cells whose elevation or known state changed since the last take_changed().
        self._changed = torch.ones((n, n), dtype=torch.bool, device=self.device)
        # World index of the lower-left cell: cell (r, c) is world cell (row0 + r, col0 + c).
        self._col0 = -(n // 2)
        self._row0 = -(n // 2)
        self._last_stamp_s = -math.inf
        self._last_inflation_s: float | None = None
        self.totals = ScanStats()
        """Sums of every :class:`ScanStats` returned so far."""
        if backend == "numba":
            self._fusion_scratch = _FusionScratch(n * n)
            # Flat numpy views of the layers the kernel writes, made once (the tensors are never
            # replaced, only written in place): making them costs microseconds per scan.
            self._fusion_layers = (
                self._layers[0].view(-1).numpy(),
                self._layers[1].view(-1).numpy(),
                self._last_update.view(-1).numpy(),
                self._changed.view(-1).numpy(),
            )

    # ----------------------------------------------------------------- layers and geometry
    @property
    def elevation(self) -> torch.Tensor:
        """Height (m) in the level frame, from the map's zero, (H, W), NaN unknown."""
        return self._layers[0]

    @property
    def variance(self) -> torch.Tensor:
        """Variance of the elevation (m^2), (H, W), NaN unknown."""
        return self._layers[1]

    @property
    def traversability(self) -> torch.Tensor:
        """Traversability T in [0, 1], (H, W), NaN unknown or not yet estimated."""
        return self._layers[2]

    @property
    def last_update_s(self) -> torch.Tensor:
        """Stamp of the last scan that touched each cell (s), float64 (H, W), NaN never."""
        return self._last_update

    @property
    def valid(self) -> torch.Tensor:
        """True where the elevation is known, bool (H, W)."""
        return ~torch.isnan(self._layers[0])

    @property
    def grid_origin(self) -> tuple[float, float]:
        """World (x, y) in metres of the lower-left corner of cell (0, 0)."""
        return (self._col0 * self.resolution_m, self._row0 * self.resolution_m)

    @property
    def center_xy(self) -> tuple[float, float]:
        """World (x, y) in metres of the map's centre (the centre of its centre cell)."""
        half = self.cells * self.resolution_m / 2.0
        origin_x, origin_y = self.grid_origin
        return (origin_x + half, origin_y + half)

    @property
    def last_stamp_s(self) -> float:
        """Stamp of the last accepted scan (s); -inf before the first."""
        return self._last_stamp_s

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) in metres of the centre of cell (row, col)."""
        origin_x, origin_y = self.grid_origin
        return (origin_x + (col + 0.5) * self.resolution_m, origin_y + (row + 0.5) * self.resolution_m)

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing world point (x, y); may lie outside the map."""
        return (
            math.floor(y / self.resolution_m) - self._row0,
            math.floor(x / self.resolution_m) - self._col0,
        )

    def set_traversability(self, traversability: torch.Tensor) -> None:
        """Store the traversability layer (H, W), values in [0, 1] or NaN, computed on this map."""
        if tuple(traversability.shape) != (self.cells, self.cells):
            raise ValueError(
                f"traversability must have shape {(self.cells, self.cells)}, "
                f"not {tuple(traversability.shape)}"
            )
        self._layers[2].copy_(traversability)

    def clear_within(self, x_m: float, y_m: float, radius_m: float) -> int:
        """Forget the cells whose centre lies within ``radius_m`` of (x_m, y_m) (world metres): they
        become unknown and are observed afresh. Returns the number of cells cleared."""
        origin_x, origin_y = self.grid_origin
        centres = (
            torch.arange(self.cells, device=self.device, dtype=torch.float64) + 0.5
        ) * self.resolution_m
        dx = centres + origin_x - x_m
        dy = centres + origin_y - y_m
        inside = (dy[:, None] ** 2 + dx[None, :] ** 2) <= radius_m**2
        self._layers[:, inside] = math.nan
        self._last_update[inside] = math.nan
        self._changed |= inside
        return int(inside.sum())

    def take_changed(self) -> torch.Tensor:
        """Cells (H, W) bool whose elevation or known state changed since the last call (all at
        first), in the current cell frame, and start a new record.

        A shift of the map marks the cells next to the side that left the map (their
        neighbourhood lost cells); the cells that come into view are unknown as before (outside
        the map counts as unknown), so they are not marked.
        """
        changed = self._changed.clone()
        self._changed.zero_()
        return changed

    def snapshot(self) -> ElevationLayers:
        """Copies of all layers as numpy arrays with the map's geometry."""
        layers = self._layers.cpu().numpy().copy()
        origin_x, origin_y = self.grid_origin
        return ElevationLayers(
            elevation_m=layers[0],
            variance_m2=layers[1],
            traversability=layers[2],
            last_update_s=self._last_update.cpu().numpy().copy(),
            valid=~np.isnan(layers[0]),
            origin_x_m=origin_x,
            origin_y_m=origin_y,
            resolution_m=self.resolution_m,
            stamp_s=self._last_stamp_s,
        )

    # ------------------------------------------------------------------------------ update
    def update(
        self,
        points: npt.NDArray[np.float32],
        sensor_origin: tuple[float, float, float],
        pose: Pose2D,
        stamp_s: float,
        ground_z_m: float = 0.0,
    ) -> ScanStats:
        """Fuse one scan: ``points`` (N, 3) in the pose's level frame (m), the sensor origin in
        that frame, the body pose in the map frame, the scan stamp (s) and the height of the
        ground under the robot in the level frame (m). Returns what happened to it.

        Raises ``ValueError`` only for an array that is not (N, 3); bad values are counted.
        """
        points = np.asarray(points)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be an (N, 3) array, not shape {points.shape}")
        received = int(points.shape[0])
        if not (math.isfinite(stamp_s) and stamp_s > self._last_stamp_s):
            return self._count(
                ScanStats(scans=1, rejected_stamp=1, received=received, dropped_rejected_scan=received)
            )
        if not (
            pose.is_finite() and all(math.isfinite(v) for v in sensor_origin) and math.isfinite(ground_z_m)
        ):
            return self._count(
                ScanStats(scans=1, rejected_pose=1, received=received, dropped_rejected_scan=received)
            )
        self._last_stamp_s = stamp_s
        recentred = self._recentre(pose.x, pose.y)
        inflations = self._inflate_variance(stamp_s)

        cap = self.config.max_points_per_scan
        if received > cap:
            points = points[:: math.ceil(received / cap)]
        subsampled = received - int(points.shape[0])
        points = np.ascontiguousarray(points, dtype=np.float32)
        origin = (float(sensor_origin[0]), float(sensor_origin[1]), float(sensor_origin[2]))

        dropped_nonfinite = dropped_voxel = 0
        if self.config.voxel_size_m > 0.0:
            points, dropped_nonfinite, dropped_voxel = _voxel_filter(points, self.config.voxel_size_m)
        band_m = (ground_z_m + self.config.min_height_m, ground_z_m + self.config.max_height_m)
        if self.fusion_backend == "numba":
            counts = self._fuse_numba(points, origin, pose, stamp_s, band_m)
        else:
            counts = self._fuse_torch(points, origin, pose, stamp_s, band_m)
        nonfinite, too_close, out_of_map, height_band, outliers, fused, cells = counts
        self._mark_robot_ground(pose, stamp_s, ground_z_m)
        return self._count(
            ScanStats(
                scans=1,
                received=received,
                subsampled=subsampled,
                dropped_nonfinite=dropped_nonfinite + nonfinite,
                dropped_voxel=dropped_voxel,
                dropped_too_close=too_close,
                dropped_out_of_map=out_of_map,
                dropped_height_band=height_band,
                outliers=outliers,
                fused=fused,
                cells_updated=cells,
                variance_inflations=inflations,
                recentred=recentred,
            )
        )

    def _mark_robot_ground(self, pose: Pose2D, stamp_s: float, ground_z_m: float) -> None:
        """Set the cells within ``robot_ground_radius_m`` of the robot to the ground it stands on
        (variance ``robot_ground_variance_m2``): the plane through the mapped ground round that
        disc (:func:`_ring_plane`), or the height ``ground_z_m`` where too little of it is mapped.
        Beyond ``robot_ground_inner_radius_m``, cells mapped more than ``robot_ground_obstacle_m``
        above that ground keep their height (an obstacle beside the robot).

        [!] Set to ``ground_z_m`` alone, the disc stood 1-1.5 cm above the floor round it whenever
        the body rode a wheel up on a stone (the base's height rises with it), and the network
        read the disc's rim as an obstacle ring round the robot: the controller, its footprint
        inside the ring, aborted three times (generated world 15 of the missions bench)."""
        radius_m = self.config.robot_ground_radius_m
        if radius_m <= 0.0:
            return
        reach = math.ceil((radius_m + ROBOT_GROUND_RING_M) / self.resolution_m) + 1
        row, col = self.world_to_cell(pose.x, pose.y)
        r0, r1 = max(row - reach, 0), min(row + reach + 1, self.cells)
        c0, c1 = max(col - reach, 0), min(col + reach + 1, self.cells)
        if r0 >= r1 or c0 >= c1:
            return
        origin_x, origin_y = self.grid_origin
        dx = (origin_x + (np.arange(c0, c1) + 0.5) * self.resolution_m - pose.x)[None, :]
        dy = (origin_y + (np.arange(r0, r1) + 0.5) * self.resolution_m - pose.y)[:, None]
        distance = np.hypot(dx, dy)
        under = distance <= radius_m
        window = self._layers[:, r0:r1, c0:c1]
        heights = window[0].cpu().numpy().astype(np.float64)
        ring = (distance > radius_m) & (distance <= radius_m + ROBOT_GROUND_RING_M) & ~np.isnan(heights)
        dx, dy = np.broadcast_to(dx, under.shape), np.broadcast_to(dy, under.shape)
        plane = _ring_plane(dx[ring], dy[ring], heights[ring])
        ground = (
            np.full(under.shape, ground_z_m) if plane is None else plane[0] + plane[1] * dx + plane[2] * dy
        )
        with np.errstate(invalid="ignore"):
            obstacle = heights - ground > self.config.robot_ground_obstacle_m  # NaN: False
        under &= (distance <= self.config.robot_ground_inner_radius_m) | ~obstacle
        under_t = torch.from_numpy(under).to(self.device)
        window[0][under_t] = torch.from_numpy(ground[under].astype(np.float32)).to(self.device)
        window[1][under_t] = self.config.robot_ground_variance_m2
        self._last_update[r0:r1, c0:c1][under_t] = stamp_s
        self._changed[r0:r1, c0:c1][under_t] = True

    def _count(self, stats: ScanStats) -> ScanStats:
        self.totals = self.totals + stats
        return stats

    def _recentre(self, x: float, y: float) -> int:
        """Shift the map by whole cells so that the robot's cell is the centre cell; 1 if it moved."""
        half = self.cells // 2
        col0 = math.floor(x / self.resolution_m) - half
        row0 = math.floor(y / self.resolution_m) - half
        shift_cols, shift_rows = col0 - self._col0, row0 - self._row0
        if shift_cols == 0 and shift_rows == 0:
            return 0
        self._col0, self._row0 = col0, row0
        n = self.cells
        if abs(shift_cols) >= n or abs(shift_rows) >= n:
            self._layers.fill_(math.nan)
            self._last_update.fill_(math.nan)
            self._changed.fill_(True)
            return 1
        for layers in (self._layers, self._last_update, self._changed):
            if layers.device.type == "cpu":
                # numpy on CPU: torch would split this copy over threads, and on a busy machine a
                # descheduled thread costs a whole time slice (milliseconds instead of microseconds).
                view = layers.numpy()
                _shift_in_place(view, shift_rows, shift_cols)
                _after_shift(view, shift_rows, shift_cols)
            else:
                rolled = torch.roll(layers, shifts=(-shift_rows, -shift_cols), dims=(-2, -1))
                _after_shift(rolled, shift_rows, shift_cols)
                layers.copy_(rolled)
        return 1

    def _inflate_variance(self, stamp_s: float) -> int:
        """Apply sigma^2 += sigma_t^2 dt to known cells when the inflation period has passed."""
        if self._last_inflation_s is None:
            self._last_inflation_s = stamp_s
            return 0
        elapsed_s = stamp_s - self._last_inflation_s
        if elapsed_s * self.config.variance_inflation_rate_hz < 1.0:
            return 0
        self._layers[1].add_(self.config.time_variance_m2_per_s * elapsed_s)  # NaN stays NaN
        self._last_inflation_s = stamp_s
        return 1

    def _map_frame(self, pose: Pose2D) -> tuple[float, float, float, float]:
        """cos(yaw), sin(yaw), and the body origin relative to the map's lower-left corner (m)."""
        origin_x, origin_y = self.grid_origin
        return (math.cos(pose.yaw), math.sin(pose.yaw), pose.x - origin_x, pose.y - origin_y)

    def _fuse_numba(
        self,
        points: npt.NDArray[np.float32],
        origin: tuple[float, float, float],
        pose: Pose2D,
        stamp_s: float,
        band_m: tuple[float, float],
    ) -> tuple[int, ...]:
        cos_yaw, sin_yaw, offset_x, offset_y = self._map_frame(pose)
        config = self.config
        scratch = self._fusion_scratch
        elevation, variance, last_update, changed = self._fusion_layers
        counts = _fuse_scan_kernel(
            points,
            origin[0],
            origin[1],
            origin[2],
            cos_yaw,
            sin_yaw,
            offset_x,
            offset_y,
            self.resolution_m,
            self.cells,
            config.sensor_noise_factor,
            config.min_point_distance_m,
            band_m[0],
            band_m[1],
            config.mahalanobis_threshold,
            config.outlier_variance_m2,
            stamp_s,
            elevation,
            variance,
            last_update,
            scratch.weight_sum,
            scratch.weighted_height_sum,
            scratch.outlier_count,
            scratch.touched,
            changed,
        )
        return tuple(int(c) for c in counts)

    def _fuse_torch(
        self,
        points_np: npt.NDArray[np.float32],
        origin: tuple[float, float, float],
        pose: Pose2D,
        stamp_s: float,
        band_m: tuple[float, float],
    ) -> tuple[int, ...]:
        config = self.config
        n = self.cells
        cos_yaw, sin_yaw, offset_x, offset_y = self._map_frame(pose)
        points = torch.from_numpy(points_np).to(self.device, torch.float64)
        finite = torch.isfinite(points).all(dim=1)
        points = points[finite]
        relative = points - torch.tensor(origin, dtype=torch.float64, device=self.device)
        distance_sq = (relative * relative).sum(dim=1)
        near = distance_sq < config.min_point_distance_m**2
        x = offset_x + cos_yaw * points[:, 0] - sin_yaw * points[:, 1]
        y = offset_y + sin_yaw * points[:, 0] + cos_yaw * points[:, 1]
        z = points[:, 2]
        inverse_resolution = 1.0 / self.resolution_m  # as the numba kernel: the same cells
        col = torch.floor(x * inverse_resolution)
        row = torch.floor(y * inverse_resolution)
        outside = ~near & ((col < 0) | (col >= n) | (row < 0) | (row >= n))
        out_of_band = ~near & ~outside & ((z < band_m[0]) | (z > band_m[1]))
        keep = ~(near | outside | out_of_band)
        cell = (row[keep] * n + col[keep]).long()
        z = z[keep]
        measurement_var = config.sensor_noise_factor * distance_sq[keep]

        elevation = self._layers[0].view(-1)
        variance = self._layers[1].view(-1)
        prior_h = elevation[cell].double()
        prior_var = variance[cell].double()
        known = ~torch.isnan(prior_h)
        outlier = known & (
            (z - prior_h).abs() > config.mahalanobis_threshold * torch.sqrt(prior_var + measurement_var)
        )
        inlier = ~outlier
        weight = 1.0 / measurement_var[inlier]
        inlier_cell = cell[inlier]
        weight_sum = torch.zeros(n * n, dtype=torch.float64, device=self.device)
        weight_sum.index_add_(0, inlier_cell, weight)
        weighted_height = torch.zeros_like(weight_sum).index_add_(0, inlier_cell, weight * z[inlier])
        outlier_count = torch.bincount(cell[outlier], minlength=n * n).double()

        old_h = elevation.double()
        old_var = variance.double()
        old_known = ~torch.isnan(old_h)
        prior_precision = torch.where(old_known, 1.0 / old_var, 0.0)
        precision = prior_precision + weight_sum
        fused = weight_sum > 0
        new_h = torch.where(
            fused, (torch.where(old_known, old_h, 0.0) * prior_precision + weighted_height) / precision, old_h
        )
        new_var = torch.where(fused, 1.0 / precision, old_var) + config.outlier_variance_m2 * outlier_count
        touched = fused | (outlier_count > 0)
        elevation.copy_(new_h.float())
        variance.copy_(new_var.float())
        self._last_update.view(-1).masked_fill_(touched, stamp_s)
        self._changed.view(-1).logical_or_(fused)
        counts = torch.stack(
            [
                (~finite).sum(),
                near.sum(),
                outside.sum(),
                out_of_band.sum(),
                outlier.sum(),
                inlier.sum(),
                touched.sum(),
            ]
        )
        return tuple(int(c) for c in counts.tolist())


def _shift_in_place(layers: npt.NDArray[np.generic], shift_rows: int, shift_cols: int) -> None:
    """Move the cells of ``layers`` (..., rows, cols) by (-shift_rows, -shift_cols) in place, as
    a roll would, except that the cells coming into view keep stale values (which
    :func:`_after_shift` then sets): one copy of what stays, instead of a roll's new array and a
    copy back (numpy copies overlapping slices correctly)."""
    rows, cols = layers.shape[-2:]
    source = layers[
        ..., max(shift_rows, 0) : rows + min(shift_rows, 0), max(shift_cols, 0) : cols + min(shift_cols, 0)
    ]
    target = layers[
        ...,
        max(-shift_rows, 0) : rows + min(-shift_rows, 0),
        max(-shift_cols, 0) : cols + min(-shift_cols, 0),
    ]
    target[...] = source


def _clear_entering_cells(
    layers: torch.Tensor | npt.NDArray[np.generic], shift_rows: int, shift_cols: int
) -> None:
    """Set to NaN the rows and columns that a roll by (-shift_rows, -shift_cols) wrapped around."""
    if shift_cols > 0:
        layers[..., -shift_cols:] = math.nan
    elif shift_cols < 0:
        layers[..., :-shift_cols] = math.nan
    if shift_rows > 0:
        layers[..., -shift_rows:, :] = math.nan
    elif shift_rows < 0:
        layers[..., :-shift_rows, :] = math.nan


def _after_shift(layers: torch.Tensor | npt.NDArray[np.generic], shift_rows: int, shift_cols: int) -> None:
    """Fix up layers rolled by (-shift_rows, -shift_cols): float layers get NaN in the cells that
    came into view; the bool change record gets those cells unmarked and the cells along the
    side that left the map marked (their neighbourhood lost cells)."""
    is_bool = layers.dtype == torch.bool if isinstance(layers, torch.Tensor) else layers.dtype == np.bool_
    if not is_bool:
        _clear_entering_cells(layers, shift_rows, shift_cols)
        return
    if shift_cols > 0:
        layers[:, -shift_cols:] = False
        layers[:, :shift_cols] = True
    elif shift_cols < 0:
        layers[:, :-shift_cols] = False
        layers[:, shift_cols:] = True
    if shift_rows > 0:
        layers[-shift_rows:, :] = False
        layers[:shift_rows, :] = True
    elif shift_rows < 0:
        layers[:-shift_rows, :] = False
        layers[shift_rows:, :] = True


def _voxel_filter(
    points: npt.NDArray[np.float32], voxel_size_m: float
) -> tuple[npt.NDArray[np.float32], int, int]:
    """Replace the points of each voxel by their centroid; returns (points, non-finite dropped, merged)."""
    finite = np.isfinite(points).all(axis=1)
    kept = points[finite]
    if kept.shape[0] == 0:
        return kept, int((~finite).sum()), 0
    keys = np.floor(kept / voxel_size_m).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((counts.shape[0], 3), dtype=np.float64)
    np.add.at(sums, inverse, kept)
    centroids = (sums / counts[:, None]).astype(np.float32)
    return centroids, int((~finite).sum()), int(kept.shape[0] - centroids.shape[0])


class _FusionScratch:
    """Per-cell accumulators of the numba kernel, kept zero between scans."""

    def __init__(self, cells: int) -> None:
        self.weight_sum = np.zeros(cells, dtype=np.float64)
        self.weighted_height_sum = np.zeros(cells, dtype=np.float64)
        self.outlier_count = np.zeros(cells, dtype=np.int64)
        self.touched = np.zeros(cells + 1, dtype=np.int64)
        """The cells touched by the scan; one slot more, which the kernel writes (and does not
        count) once every cell is touched."""


@numba.njit(cache=True, nogil=True)
def _fuse_scan_kernel(
    points: npt.NDArray[np.float32],
    sensor_x: float,
    sensor_y: float,
    sensor_z: float,
    cos_yaw: float,
    sin_yaw: float,
    offset_x: float,
    offset_y: float,
    resolution: float,
    cells: int,
    noise_factor: float,
    min_distance: float,
    min_height: float,
    max_height: float,
    gate: float,
    outlier_variance: float,
    stamp: float,
    elevation: npt.NDArray[np.float32],
    variance: npt.NDArray[np.float32],
    last_update: npt.NDArray[np.float64],
    weight_sum: npt.NDArray[np.float64],
    weighted_height_sum: npt.NDArray[np.float64],
    outlier_count: npt.NDArray[np.int64],
    touched: npt.NDArray[np.int64],
    changed: npt.NDArray[np.bool_],
) -> npt.NDArray[np.int64]:
    """Three passes: the points through the filters, the kept ones gated against the prior and
    accumulated, then the touched cells updated.

    The first pass writes each kept point's cell, measurement variance and height to the next
    free slot and advances only when the point passes (no branch): the points of a scan come in
    any order, and a branch per filter taken at random cost more than all the arithmetic. The
    second pass visits the kept points in their order, so every cell sees its points in the order
    of the sequential update.

    ``changed`` is set where a cell's elevation was written.

    Returns counts: non-finite, too close, out of map, height band, outliers, fused, cells updated.
    """
    count = points.shape[0]
    min_distance_sq = min_distance * min_distance
    inverse_resolution = 1.0 / resolution  # a product instead of two divisions per point
    gate_sq = gate * gate
    last_index = np.float64(cells - 1)
    kept_cell = np.empty(count, dtype=np.int64)
    kept_variance = np.empty(count, dtype=np.float64)
    kept_height = np.empty(count, dtype=np.float64)
    nonfinite = too_close = out_of_map = height_band = kept = 0
    for i in range(count):
        px = np.float64(points[i, 0])
        py = np.float64(points[i, 1])
        pz = np.float64(points[i, 2])
        total = px + py + pz
        finite = total - total == 0.0  # False for NaN or inf in any (float32 values cannot overflow it)
        dx = px - sensor_x
        dy = py - sensor_y
        dz = pz - sensor_z
        distance_sq = dx * dx + dy * dy + dz * dz
        far_enough = distance_sq >= min_distance_sq
        # Fractional cell coordinates; compared as floats so that far points cannot overflow.
        col = (offset_x + cos_yaw * px - sin_yaw * py) * inverse_resolution
        row = (offset_y + sin_yaw * px + cos_yaw * py) * inverse_resolution
        in_map = (col >= 0.0) & (col < cells) & (row >= 0.0) & (row < cells)
        in_band = (pz >= min_height) & (pz <= max_height)
        nonfinite += not finite
        too_close += finite & (not far_enough)
        out_of_map += finite & far_enough & (not in_map)
        height_band += finite & far_enough & in_map & (not in_band)
        # Written for every point, kept only when it passes: the slot is overwritten otherwise
        # (and a NaN coordinate's cell, whatever it converts to, is never read).
        kept_cell[kept] = int(min(max(row, 0.0), last_index)) * cells + int(min(max(col, 0.0), last_index))
        kept_variance[kept] = noise_factor * distance_sq
        kept_height[kept] = pz
        kept += finite & far_enough & in_map & in_band
    outliers = fused = 0
    touched_count = 0
    for k in range(kept):
        cell = kept_cell[k]
        pz = kept_height[k]
        measurement_var = kept_variance[k]
        # The cell joins the touched list on its first point of the scan (no branch, as above).
        touched[touched_count] = cell
        touched_count += (weight_sum[cell] == 0.0) & (outlier_count[cell] == 0)
        prior_h = np.float64(elevation[cell])
        residual = pz - prior_h  # |residual| > gate * sigma, squared: no square root
        if not math.isnan(prior_h) and residual * residual > gate_sq * (
            np.float64(variance[cell]) + measurement_var
        ):
            outlier_count[cell] += 1
            outliers += 1
            continue
        weight = 1.0 / measurement_var
        weight_sum[cell] += weight
        weighted_height_sum[cell] += weight * pz
        fused += 1
    for j in range(touched_count):
        cell = touched[j]
        if weight_sum[cell] > 0.0:
            prior_h = np.float64(elevation[cell])
            if math.isnan(prior_h):
                posterior_variance = 1.0 / weight_sum[cell]
                height = weighted_height_sum[cell] * posterior_variance
            else:
                # (h / v + S) / (1 / v + W), with one division: (h + S v) / (1 + W v)
                prior_variance = np.float64(variance[cell])
                scale = 1.0 / (1.0 + weight_sum[cell] * prior_variance)
                height = (prior_h + weighted_height_sum[cell] * prior_variance) * scale
                posterior_variance = prior_variance * scale
            elevation[cell] = height
            variance[cell] = posterior_variance + outlier_variance * outlier_count[cell]
            changed[cell] = True
        else:
            variance[cell] = np.float64(variance[cell]) + outlier_variance * outlier_count[cell]
        last_update[cell] = stamp
        weight_sum[cell] = 0.0
        weighted_height_sum[cell] = 0.0
        outlier_count[cell] = 0
    return np.array(
        [nonfinite, too_close, out_of_map, height_band, outliers, fused, touched_count], dtype=np.int64
    )
