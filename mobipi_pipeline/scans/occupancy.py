"""A 2-D occupancy grid from a scan's depth points, and a vectorised robot-footprint check on it.

Obstacles are points in the reference's collision band, 0.05 m to 1.0 m above the floor, checked where the
robot has a body at those heights: the base's feet box against points up to ``PEDESTAL_TOP`` (0.40 m), the
narrow column above it (support posts, the arm's first link) against the whole band. The tucked arm, which
reaches ahead of the base above counter height, is checked against a third grid of points between
``ARM_Z_MIN`` (1.245 m, just under the tucked gripper) and 1.6 m (walls, wall cabinets, tall appliances). With
the whole band over the whole feet box, a training pose failed where an open microwave door or a counter's lip
at 0.7-1.0 m overhangs the feet box (close_door in test-3, turn_on_microwave in test-4), though the demos start
there and MuJoCo finds no contact.

The floor's extent (``floor``, what the footprint must stand inside) is the rectangle covered by floor points
and by the scan's base positions' footprints (the scanning robot stood there): a scan that looks at the fixtures
sees floor only near them (in test-0 y 2.88-3.90 of a 3.90 m deep room), and every task's training pose stood
half outside that rectangle. The planner grows it again to cover the robot's start (``with_floor_under``). The
search's box stays the floor points' rectangle (``seen_floor``, the reference's floor rectangle): the grown one
spread smoke's 64 initial poses over twice the area in test-0.
``is_free(x, y, yaw)`` takes arrays.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobipi_pipeline.scans.nerfstudio_format import Scan, ScanError
from mobipi_pipeline.scans.pointcloud import backproject
from mobipi_pipeline.sim.footprint import (ARM_FRONT, ARM_Z_MIN, COLUMN_AHEAD, COLUMN_HALF_WIDTH, FOOTPRINT_HALF,
                                           FOOTPRINT_OFFSET, PEDESTAL_TOP, footprint_rects, rect_corners)

Z_MIN, Z_MAX = 0.05, 1.0
ARM_Z_MAX = 1.6
ARM_HALF_WIDTH = 0.12


@dataclass
class OccupancyGrid:
    occupied: np.ndarray       # (H, W) bool, row = y index, col = x index: obstacles 0.05-1.0 m
    origin: np.ndarray         # world xy of cell (0, 0)'s corner
    resolution: float
    floor: np.ndarray          # [xmin, ymin, xmax, ymax] of the floor
    occupied_high: np.ndarray  # (H, W) bool: obstacles ARM_Z_MIN-1.6 m (for the arm)
    occupied_low: np.ndarray | None = None  # (H, W) bool: obstacles 0.05 m-PEDESTAL_TOP (the feet box); None: ``occupied``
    seen_floor: np.ndarray | None = None    # [xmin, ymin, xmax, ymax] of the scan's floor points: the search's box
                                            # (the reference's floor rectangle); None: ``floor``

    def __post_init__(self):
        if self.occupied_low is None:
            self.occupied_low = self.occupied
        if self.seen_floor is None:
            self.seen_floor = self.floor

    def to_npz(self, path: Path) -> None:
        np.savez_compressed(path, occupied=self.occupied, occupied_high=self.occupied_high,
                            occupied_low=self.occupied_low, origin=self.origin, resolution=self.resolution,
                            floor=self.floor, seen_floor=self.seen_floor)

    @classmethod
    def from_npz(cls, path: Path) -> "OccupancyGrid":
        d = np.load(path)
        low = d["occupied_low"].astype(bool) if "occupied_low" in d else None
        return cls(d["occupied"].astype(bool), d["origin"], float(d["resolution"]), d["floor"],
                   d["occupied_high"].astype(bool), low, d["seen_floor"] if "seen_floor" in d else None)

    def with_floor_under(self, poses) -> "OccupancyGrid":
        """This grid with its floor rectangle grown to cover the footprints of base ``poses`` (N, 3) where the
        robot is known to stand (the planner's start): the arrays are shared, not copied."""
        return dataclasses.replace(self, floor=covering_footprints(self.floor, poses))

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ij = np.floor((xy - self.origin) / self.resolution).astype(np.int64)
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < self.occupied.shape[1]) & (ij[..., 1] >= 0) & (ij[..., 1] < self.occupied.shape[0])
        return ij[..., 0].clip(0, self.occupied.shape[1] - 1), ij[..., 1].clip(0, self.occupied.shape[0] - 1), inside

    def is_free(self, x, y, yaw, margin: float = 0.0, floor_margin: float = 0.0, arm: bool = True) -> np.ndarray:
        """Vectorised footprint check: arrays x, y, yaw (broadcast) -> bool array. ``arm=False`` checks the
        base (feet box and column) only, not the tucked arm's box in the ARM_Z_MIN-1.6 m band."""
        x, y, yaw = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(yaw, float))
        shape = x.shape
        x, y, yaw = x.reshape(-1), y.reshape(-1), yaw.reshape(-1)
        back = FOOTPRINT_OFFSET[0] - FOOTPRINT_HALF[0] - margin
        base_front = FOOTPRINT_OFFSET[0] + FOOTPRINT_HALF[0] + margin
        half_y = FOOTPRINT_HALF[1] + margin
        base = self._box_samples(back, base_front, -half_y, half_y)
        column = self._box_samples(COLUMN_AHEAD[0] - margin, COLUMN_AHEAD[1] + margin,
                                   -COLUMN_HALF_WIDTH - margin, COLUMN_HALF_WIDTH + margin)
        arm_box = self._box_samples(base_front, ARM_FRONT + margin, -ARM_HALF_WIDTH - margin, ARM_HALF_WIDTH + margin)
        free = np.ones(len(x), bool)
        fx0, fy0, fx1, fy1 = self.floor
        bands = [(base, self.occupied_low, True), (column, self.occupied, False)]
        if arm:
            bands.append((arm_box, self.occupied_high, False))
        for samples, grid, check_floor in bands:
            c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
            wx = x[:, None] + c * samples[None, :, 0] - s * samples[None, :, 1]
            wy = y[:, None] + s * samples[None, :, 0] + c * samples[None, :, 1]
            i, j, inside = self.cells(np.stack([wx, wy], -1))
            free &= ~(grid[j, i] & inside).any(1)
            if check_floor:  # the arm may reach over counters, where the scan sees no floor
                in_floor = (wx >= fx0 + floor_margin) & (wx <= fx1 - floor_margin) & (wy >= fy0 + floor_margin) & (wy <= fy1 - floor_margin)
                free &= in_floor.all(1)
        return free.reshape(shape)

    def _box_samples(self, x0, x1, y0, y1) -> np.ndarray:
        step = self.resolution * 0.7
        LX, LY = np.meshgrid(np.r_[np.arange(x0, x1, step), x1], np.r_[np.arange(y0, y1, step), y1])
        return np.stack([LX.ravel(), LY.ravel()], 1)

    def image(self) -> np.ndarray:
        """RGB image (north up): white free floor, black obstacles, grey outside the floor."""
        h, w = self.occupied.shape
        img = np.full((h, w, 3), 255, np.uint8)
        ys, xs = np.mgrid[0:h, 0:w]
        cx = self.origin[0] + (xs + 0.5) * self.resolution
        cy = self.origin[1] + (ys + 0.5) * self.resolution
        fx0, fy0, fx1, fy1 = self.floor
        img[~((cx >= fx0) & (cx <= fx1) & (cy >= fy0) & (cy <= fy1))] = 160
        img[self.occupied] = 0
        return img[::-1].copy()


@functools.lru_cache(maxsize=8)
def load_occupancy_cached(path: str) -> OccupancyGrid:
    """``OccupancyGrid.from_npz`` once per path and process (rollout and demo workers plan on the same few
    grids, episode after episode). Treat the grid as read-only."""
    return OccupancyGrid.from_npz(Path(path))


def scan_points(scan: Scan, stride: int = 1) -> np.ndarray:
    pts = []
    for i in range(len(scan)):
        d = scan.depth(i)
        if d is None:
            continue
        p, _ = backproject(d[::stride, ::stride], scan.K / np.array([[stride], [stride], [1]]), scan.c2w[i])
        pts.append(p)
    return np.concatenate(pts)


def covering_footprints(rect: np.ndarray, poses) -> np.ndarray:
    """[xmin, ymin, xmax, ymax] ``rect`` grown to cover the footprints of base ``poses`` (N, 3); N = 0: ``rect``."""
    poses = np.asarray(poses, float).reshape(-1, 3)
    if not len(poses):
        return np.asarray(rect, float)
    corners = rect_corners(footprint_rects(poses)).reshape(-1, 2)
    return np.r_[np.minimum(rect[:2], corners.min(0)), np.maximum(rect[2:], corners.max(0))]


def floor_rectangles(scan: Scan, floor_pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([xmin, ymin, xmax, ymax] of the floor points (0.2-99.8th percentiles), the same grown to cover the
    footprints of the base positions the scan was taken from, where it records them (``scan_positions``))."""
    seen = np.r_[np.percentile(floor_pts[:, :2], 0.2, axis=0), np.percentile(floor_pts[:, :2], 99.8, axis=0)]
    return seen, covering_footprints(seen, scan.meta.get("scan_positions") or [])


def build_occupancy(scan: Scan, resolution: float = 0.025, z_min: float = Z_MIN, z_max: float = Z_MAX,
                    arm_z_min: float = ARM_Z_MIN) -> OccupancyGrid:
    pts = scan_points(scan)
    floor_pts = pts[np.abs(pts[:, 2]) < 0.02]
    if len(floor_pts) < 100:
        raise ScanError(f"scan {scan.root}: too few floor points ({len(floor_pts)}) to find the floor; scan more "
                        "views, or views that look down at it")
    seen, floor = floor_rectangles(scan, floor_pts)
    lo, hi = floor[:2], floor[2:]
    origin = lo - 0.25
    shape = np.ceil((hi + 0.25 - origin) / resolution).astype(int)
    grids = []
    for a, b in ((z_min, z_max), (arm_z_min, ARM_Z_MAX), (z_min, PEDESTAL_TOP)):
        occ = np.zeros((shape[1], shape[0]), bool)
        obs = pts[(pts[:, 2] >= a) & (pts[:, 2] <= b)]
        ij = np.floor((obs[:, :2] - origin) / resolution).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
        occ[ij[ok, 1], ij[ok, 0]] = True
        grids.append(occ)
    return OccupancyGrid(grids[0], origin, resolution, floor, grids[1], grids[2], seen)


def write_occupancy(grid: OccupancyGrid, out_dir: Path) -> dict:
    from mobipi_pipeline.sim.scene_artifacts import png_bytes

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grid.to_npz(out_dir / "occupancy.npz")
    (out_dir / "occupancy.png").write_bytes(png_bytes(grid.image()))
    meta = {"resolution": grid.resolution, "origin": grid.origin.tolist(), "floor": grid.floor.tolist(),
            "seen_floor": grid.seen_floor.tolist(),
            "shape": list(grid.occupied.shape), "occupied_fraction": float(grid.occupied.mean())}
    (out_dir / "occupancy.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
