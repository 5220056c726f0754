"""Issues 6 and 7 without Dagster (for a GPU machine that has no Dagster/MLflow): scans, occupancy and splats of
scenes, DINO feature banks of the demos, the pose-search fidelity study, mobile evaluation of the placement
methods and the benchmark report, with the same library calls, seeds and data-lake layout as the assets
``scene_scans`` / ``occupancy_maps`` / ``scene_splats``, ``dino_feature_banks``, ``pose_optimisation_runs``,
``evaluation_runs`` and ``benchmark_report``. Runs next to ``scripts/policy_experiment.py`` (same lake).

    python scripts/scene_experiment.py --profile small --stage scene --scenes test-0 test-1
    python scripts/scene_experiment.py --profile small --stage bank --tasks close_drawer
    python scripts/scene_experiment.py --profile small --stage search --tasks close_drawer --scenes test-0 --out DIR
    python scripts/scene_experiment.py --profile small --stage evaluate --tasks close_drawer --scenes test-0 \\
        --methods mobipi policy_default --out DIR
    python scripts/scene_experiment.py --profile small --stage report --out DIR

Each stage skips what already exists in the lake; a JSON summary per stage goes to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mobipi_pipeline.seeds import partition_seed, search_seeds  # noqa: E402
from mobipi_pipeline.io.data_lake import DataLake  # noqa: E402
from mobipi_pipeline.profiles import get_profile  # noqa: E402
from mobipi_pipeline.sim.layout import scene_for_key  # noqa: E402

BANK_DIM = 128  # as the dino_feature_banks asset


def scene(lake, profile, key, splat: bool = True):
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy
    from mobipi_pipeline.scans.scan import capture_scan
    from mobipi_pipeline.splats.pipeline import train_from_scan

    out = {"scene": key}
    spec = scene_for_key(key)
    t = time.perf_counter()
    if not (lake.path("scene_scans", key) / "transforms.json").exists():
        with lake.writing("scene_scans", key) as tmp:
            manifest = capture_scan(spec, tmp, profile.scan_positions, profile.scan_image_size,
                                    seed=partition_seed("scene_scans", key), progress=True)
            (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        out["scan_seconds"] = round(time.perf_counter() - t, 1)
    scan_dir = lake.path("scene_scans", key)
    if not (lake.path("occupancy_maps", key) / "occupancy.npz").exists():
        with lake.writing("occupancy_maps", key) as tmp:
            write_occupancy(build_occupancy(read_scan(scan_dir, check_images=False)), tmp)
    if splat and not (lake.path("scene_splats", key) / "splat.json").exists():
        with lake.writing("scene_splats", key) as tmp:
            meta = train_from_scan(scan_dir, tmp, profile.splat_steps, seed=partition_seed("scene_splats", key),
                                   max_points=profile.splat_init_points, progress=True, densify=profile.splat_densify)
        out.update(splat_backend=meta["backend"], splat_seconds=meta["seconds"], gaussians=meta["gaussians"],
                   heldout_psnr=round(meta["heldout"]["psnr"], 2), heldout_depth_l1_m=round(meta["heldout"]["depth_l1_m"], 4))
    return out


def _dino(input_size: int = 224):
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2

    return DenseDino(load_dinov2(), input_size=input_size)


def bank(lake, profile, task):
    from mobipi_pipeline.features.bank import bank_from_demos

    dest = lake.path("dino_feature_banks", task) / "bank.pt"
    if dest.exists():
        return {"task": task, "skipped": True}
    t = time.perf_counter()
    b = bank_from_demos(lake.require("mimicgen_demos", task, "demos.hdf5"), _dino(profile.dino_input_size), dim=BANK_DIM,
                        seed=partition_seed("bank", task))
    with lake.writing("dino_feature_banks", task) as tmp:
        b.save(tmp / "bank.pt")
    return {"task": task, "entries": int(b.dense.shape[0]), "seconds": round(time.perf_counter() - t, 1)}


def _scene_inputs(lake, key):
    from mobipi_pipeline.scans.occupancy import OccupancyGrid

    occ_path = lake.require("occupancy_maps", key, "occupancy.npz")
    return OccupancyGrid.from_npz(occ_path), occ_path, lake.require("scene_splats", key, "splat.json").parent


def search(lake, profile, task, key, seeds, dino, out: Path, kobj: str | None = None):
    """The ``pose_optimisation_runs`` searches of (task, scene), plus random valid poses as the baseline.
    ``kobj`` overrides ``ScoreConfig.kobj``; its searches go to ``pose_optimisation_runs_kobj-<kobj>``, beside the
    default's."""
    from mobipi_pipeline.features.bank import FeatureBank
    from mobipi_pipeline.score.kscore import ScoreConfig
    from mobipi_pipeline.search.partition import search_partition
    from mobipi_pipeline.search.pipeline import SearchBudget

    def show(run, s):
        print(f"{task} {key} seed {run.seed}: K {s['best_score']:.3f}, {s['distance_cm']} cm, {s['yaw_error_deg']} deg "
              f"(random valid median {s['random_valid_median_cm']} cm, {s['random_valid_median_yaw_deg']} deg), "
              f"{s['evaluations']} evals, {s['seconds']} s",
              flush=True)

    occ, _, splat_dir = _scene_inputs(lake, key)
    b = FeatureBank.load(lake.require("dino_feature_banks", task, "bank.pt"))
    part = f"{key}|{task}"
    asset = "pose_optimisation_runs" + (f"_kobj-{kobj}" if kobj else "")
    cfg = ScoreConfig() if kobj is None else dataclasses.replace(ScoreConfig(), kobj=kobj)
    with lake.writing(asset, part) as tmp:
        runs = search_partition(scene_for_key(key), task, splat_dir, occ, b, search_seeds(task, key, seeds),
                                SearchBudget.of(profile), tmp, dino=dino, render_size=profile.score_render_size,
                                random_baseline=200, on_run=show, config=cfg)
    out.mkdir(parents=True, exist_ok=True)
    first = runs[0]["seed"]
    png = lake.path(asset, part) / f"topdown_seed{first}.png"
    (out / f"topdown_{task}_{key}.png").write_bytes(png.read_bytes())
    return runs


def evaluate_part(lake, profile, task, key, methods, dino, workers):
    from mobipi_pipeline.benchmark.evaluation import evaluate_partition

    part = f"{key}|{task}"
    if (lake.path("evaluation_runs", part) / "summary.json").exists():
        return json.loads((lake.path("evaluation_runs", part) / "summary.json").read_text())
    if not (lake.path("kitchen_scenes", key) / "spec.json").exists():  # the spec as the kitchen_scenes asset keeps it
        with lake.writing("kitchen_scenes", key) as tmp:
            (tmp / "spec.json").write_text(scene_for_key(key).to_json() + "\n")
    summary = evaluate_partition(lake, profile, task, key, methods, dino, workers)
    print(json.dumps(summary), flush=True)
    return summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="small")
    ap.add_argument("--stage", choices=["scene", "bank", "search", "evaluate", "report"], required=True)
    ap.add_argument("--tasks", nargs="+", default=None)
    ap.add_argument("--scenes", nargs="+", default=None)
    ap.add_argument("--methods", nargs="+", default=None, help="placement methods (default: every registered one)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--kobj", choices=["visible", "placement"], default=None,
                    help="search stage: override ScoreConfig.kobj (its searches go to their own lake folder)")
    ap.add_argument("--search-seeds", type=int, default=None, help="searches per (task, scene); default eval_seeds")
    ap.add_argument("--episodes", type=int, default=None, help="override: evaluation episodes per seed")
    ap.add_argument("--seeds", type=int, default=None, help="override: evaluation seeds")
    ap.add_argument("--name", default=None, help="data-lake profile folder (default: the profile's name)")
    ap.add_argument("--out", default="scene_experiment_out")
    ap.add_argument("--no-splat", action="store_true", help="scene stage: scan + occupancy only (training layouts)")
    a = ap.parse_args()
    profile = get_profile(a.profile)
    over = {k: v for k, v in {"eval_episodes": a.episodes, "eval_seeds": a.seeds}.items() if v is not None}
    if over or a.name:
        profile = dataclasses.replace(profile, name=a.name or profile.name, **over)
    lake = DataLake(DataLake(None).root / profile.name)
    tasks, scenes = a.tasks or list(profile.tasks), a.scenes or list(profile.test_scenes)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.stage == "scene":
        res = [scene(lake, profile, k, splat=not a.no_splat) for k in scenes]
    elif a.stage == "bank":
        res = [bank(lake, profile, t) for t in tasks]
    elif a.stage == "search":
        dino = _dino()
        res = [r for t in tasks for k in scenes for r in search(lake, profile, t, k, a.search_seeds or profile.eval_seeds,
                                                                dino, out, a.kobj)]
    elif a.stage == "evaluate":
        from mobipi_pipeline.benchmark.methods import method_names

        dino = _dino()
        res = [evaluate_part(lake, profile, t, k, a.methods or method_names(), dino, a.workers) for t in tasks for k in scenes]
    else:
        from mobipi_pipeline.benchmark.report_build import build_report

        rep = build_report(lake, profile)
        (out / "report.md").write_text(rep["markdown"])
        (out / "bar_chart.png").write_bytes(rep["bar_chart"])
        res = rep["table"]
    (out / f"{a.stage}.json").write_text(json.dumps(res, indent=2, default=str) + "\n")
    print(json.dumps(res, indent=2, default=str))


if __name__ == "__main__":
    main()
