"""Scan + splat variants of one scene; held-out PSNR; K at the training pose (splat + robot) vs sim."""
import argparse, json, sys, time, dataclasses
from pathlib import Path
import numpy as np
sys.path.insert(0, "/work/main/benchmarks")
ap = argparse.ArgumentParser()
ap.add_argument("--scene"); ap.add_argument("--name")
ap.add_argument("--heading", default="random"); ap.add_argument("--positions", type=int, default=8)
ap.add_argument("--size", type=int, default=64); ap.add_argument("--steps", type=int, default=300)
ap.add_argument("--points", type=int, default=12000); ap.add_argument("--open", action="store_true")
ap.add_argument("--bank", default="/work/main/data_lake/smoke/dino_feature_banks/close_door/bank.pt")
ap.add_argument("--base", action="store_true"); ap.add_argument("--task", default="close_door"); ap.add_argument("--nok", action="store_true")
a = ap.parse_args()
import torch; torch.set_num_threads(1)
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.splats.pipeline import train_from_scan
from mobipi_pipeline.sim.footprint import initial_fixture_state
spec = load_scene(a.scene)
root = Path("/tmp/exp") / a.name
scan_dir = root / "scan" / a.scene; spl = root / "splats" / a.scene
t = time.time()
fs = initial_fixture_state(spec, a.task, 0.95) if a.open else None
capture_scan(spec, scan_dir, a.positions, a.size, seed=1234, heading=a.heading, base_camera=a.base, fixture_state=fs)
ts = time.time() - t
meta = train_from_scan(scan_dir, spl, a.steps, seed=5, backend="torch", max_points=a.points or None, densify=False)
print(f"{a.name} {a.scene}: scan {ts:.0f}s splat {meta['seconds']:.0f}s  init {meta['init_heldout']['psnr']:.2f} dB ssim {meta['init_heldout']['ssim']:.3f} -> {meta['heldout']['psnr']:.2f} dB ssim {meta['heldout']['ssim']:.3f} depth {meta['heldout']['depth_l1_m']:.3f} bg {meta['background']} pts {meta['init_points']}", flush=True)
if not a.nok:
    import score_landscape
    score_landscape.main(["--bank", a.bank, "--task", a.task, "--scenes", a.scene, "--half", "1", "--step-cm", "3", "--step-deg", "3", "--splats", str(root / "splats"), "--robot"])
