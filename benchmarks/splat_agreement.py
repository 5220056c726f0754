"""Does the splat's score agree with the simulator's? Per test scene, K at the training-relative pose from the
profile's splat (the arm pasted in where the profile does so) and from simulator renders, on the same bank and
the same grid around that pose; their ratio (the limit: >= 0.9), the splat's held-out PSNR / SSIM, and where
each K's maximum lies (cm / deg from the pose).

    python benchmarks/splat_agreement.py --bank LAKE/smoke/dino_feature_banks/close_door/bank.pt \
        --task close_door [--profile smoke] [--scenes test-0 ... test-4] [--splats LAKE/smoke/scene_splats] \
        [--work DIR] [--half 2] [--step-cm 2] [--step-deg 2] [--out FILE.md]

A scene without a splat under ``--splats`` gets one built under ``--work`` the way the ``scene_scans`` and
``scene_splats`` assets build it (the profile's scan settings, steps and initial points; their partition seeds),
so scenes outside the profile are measured at its scale too; such a folder is reused only where its
``settings.json`` matches the profile's scan and splat settings. The cone and K_col are off: every grid pose is
rendered and scored.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from harness import bank_or_exit, fail, markdown_table, scenes_or_exit
from score_landscape import grid_offsets, peak, poses_from_offsets

LIMIT = 0.9
# the profile's fields a scan and its splat are built from (a --work folder built under others is rebuilt)
SPLAT_SETTINGS = ("scan_positions", "scan_image_size", "scan_heading", "scan_base_camera", "scan_task_state",
                  "splat_steps", "splat_init_points", "splat_densify")


def splat_for(key: str, spec, profile, splats: Path | None, work: Path, log=print) -> Path:
    """The scene's splat folder: ``splats/<key>`` if there, else built under ``work/<key>`` as the assets do."""
    from mobipi_pipeline.scans.scan import capture_profile_scan
    from mobipi_pipeline.seeds import partition_seed
    from mobipi_pipeline.splats.pipeline import train_from_scan

    if splats is not None and (splats / key / "splat.json").is_file():
        return splats / key
    out = work / profile.name / key
    settings = {f: getattr(profile, f) for f in SPLAT_SETTINGS}
    stamp = out / "settings.json"
    if (out / "splat" / "splat.json").is_file() and stamp.is_file() and json.loads(stamp.read_text()) == settings:
        return out / "splat"
    if out.exists():  # built under other settings (or before they were recorded), or cut off: built again
        log(f"{key}: {out} was not built with the profile's scan and splat settings; building it again")
        shutil.rmtree(out)
    t = time.perf_counter()
    capture_profile_scan(spec, profile, out / "scan", seed=partition_seed("scene_scans", key))
    train_from_scan(out / "scan", out / "splat", profile.splat_steps, seed=partition_seed("scene_splats", key),
                    backend="auto", max_points=profile.splat_init_points, densify=profile.splat_densify)
    stamp.write_text(json.dumps(settings))
    log(f"{key}: scan and splat at {profile.name}'s scale in {time.perf_counter() - t:.0f} s")
    return out / "splat"


def describe(o) -> str:
    return f"{100 * np.hypot(o[0], o[1]):.1f} cm / {abs(np.degrees(o[2])):.0f} deg"


def main(argv=None):
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.profiles import PROFILES
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
    from mobipi_pipeline.score.renderers import SimRenderer, SplatRenderer
    from mobipi_pipeline.score.robot_layer import robot_layer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import training_base_pose
    from mobipi_pipeline.splats.model import load_splat

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bank", type=Path, required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--splats", type=Path, default=None, help="a lake's scene_splats folder (DIR/<scene>/)")
    ap.add_argument("--work", type=Path, default=Path("data_lake/splat_agreement"))
    ap.add_argument("--half", type=int, default=2)
    ap.add_argument("--step-cm", type=float, default=2.0)
    ap.add_argument("--step-deg", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.profile not in PROFILES:
        fail(f"--profile {a.profile!r}: not a profile; valid: {', '.join(PROFILES)}")
    profile = PROFILES[a.profile]
    if profile.score_renderer != "splat":
        fail(f"--profile {a.profile!r} scores with the {profile.score_renderer}, not a splat: nothing to compare")
    for flag, v in (("--half", a.half), ("--step-cm", a.step_cm), ("--step-deg", a.step_deg)):
        if v <= 0:
            fail(f"{flag}: expected a number > 0, got {v}")
    bank = bank_or_exit(a.bank, a.task)
    specs = scenes_or_exit(a.scenes)
    size = bank.dino_input_size
    cfg = dataclasses.replace(ScoreConfig(), cone_half_angle_deg=180.0, use_kcol=False)
    dino = DenseDino(load_dinov2(), input_size=size)
    offsets = grid_offsets(a.half, a.step_cm, a.step_deg)
    centre = len(offsets) // 2
    layer = robot_layer(a.task, size) if profile.score_robot_layer else None
    rows = []
    for key, spec in zip(a.scenes, specs):
        t = time.perf_counter()
        folder = splat_for(key, spec, profile, a.splats, a.work)
        _, meta = load_splat(folder)
        occ = quick_occupancy(spec)[0]
        env = KitchenTaskEnv(spec, a.task, camera_names=[])
        try:
            env.reset_episode(0)
            g = np.asarray(training_base_pose(spec, a.task), float)
            poses = poses_from_offsets(g, offsets)
            ks = {}
            for name, renderer in (("sim", SimRenderer(env, size=size)),
                                   ("splat", SplatRenderer.from_folder(folder, size=size, robot_layer=layer))):
                scorer = PoseScorer(bank, renderer, dino, occ, g, spec.targets[a.task], config=cfg,
                                    floor_rect=occ.seen_floor)
                ks[name] = np.concatenate([scorer(poses[i:i + 64]).scores for i in range(0, len(poses), 64)])
        finally:
            env.close()
        (ksim, osim), (kspl, ospl) = peak(ks["sim"], offsets), peak(ks["splat"], offsets)
        row = {"scene": key, "psnr": meta["heldout"]["psnr"], "ssim": meta["heldout"]["ssim"],
               "init_psnr": meta["init_heldout"]["psnr"], "k_sim": float(ks["sim"][centre]),
               "k_splat": float(ks["splat"][centre]), "max_sim": describe(osim), "max_splat": describe(ospl)}
        row["ratio"] = row["k_splat"] / row["k_sim"] if row["k_sim"] > 0 else float("nan")
        rows.append(row)
        print(f"{a.task} {key}: K at the pose {row['k_splat']:.3f} (splat) / {row['k_sim']:.3f} (simulator) = "
              f"{row['ratio']:.2f} (limit {LIMIT}); PSNR {row['psnr']:.1f} dB (init {row['init_psnr']:.1f}); max of "
              f"K: splat {row['max_splat']}, simulator {row['max_sim']} from the pose; {time.perf_counter() - t:.0f} s",
              flush=True)
    n = 2 * a.half + 1
    md = [f"{a.task}, {profile.name} splats against simulator renders ({size} px, the same bank; a {n}^3 grid of "
          f"{a.step_cm:g} cm / {a.step_deg:g} deg around the training-relative pose; limit: K ratio >= {LIMIT})\n"]
    md += markdown_table(
        ["scene", "held-out PSNR (init)", "SSIM", "K splat", "K simulator", "ratio", "splat's max at",
         "simulator's max at"],
        ([r["scene"], f"{r['psnr']:.1f} dB ({r['init_psnr']:.1f})", f"{r['ssim']:.3f}", f"{r['k_splat']:.3f}",
          f"{r['k_sim']:.3f}", f"{r['ratio']:.2f}", r["max_splat"], r["max_sim"]] for r in rows))
    ok = sum(r["ratio"] >= LIMIT for r in rows)
    md.append(f"\n{ok} of {len(rows)} scenes at or above the limit\n")
    print("\n".join(md))
    if a.out:
        atomic_write_bytes(a.out, "\n".join(md).encode())


if __name__ == "__main__":
    main()
