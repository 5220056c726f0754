"""A scene's occupancy grid from a fresh, throw-away scan (for scripts and diagnostics that need K_col without a
data lake): scan into a temporary folder, build the grid, delete the scan."""

from __future__ import annotations

import tempfile
from pathlib import Path

from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import OccupancyGrid, build_occupancy
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.sim.footprint import ARM_Z_MIN


def quick_occupancy(spec, positions: int = 40, size: int = 96, seed: int = 0,
                    arm_z_mins: tuple[float, ...] = (ARM_Z_MIN,)) -> list[OccupancyGrid]:
    """One grid per lower edge of the arm band in ``arm_z_mins``, all from the same scan of ``spec``."""
    with tempfile.TemporaryDirectory() as d:
        capture_scan(spec, Path(d) / "scan", positions=positions, size=size, seed=seed)
        scan = read_scan(Path(d) / "scan")  # build_occupancy reads its depth images: inside the folder's lifetime
        return [build_occupancy(scan, arm_z_min=b) for b in arm_z_mins]
