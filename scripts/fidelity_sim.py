"""Fidelity of the pose search on the CPU, with simulator renders in place of the splats: for each test scene
and seed, the seeded start pose, a scan -> occupancy grid, K(p) on MuJoCo renders of the base cameras, the BO
search under a budget, and random valid poses; then the fidelity table (``scripts/fidelity_summary.py``).
A proxy for the GPU figure (splat renders, small budget), for comparing score settings where no GPU is.

    python scripts/fidelity_sim.py --bank FILE.pt --task close_drawer --scenes test-0 test-1 --seeds 2 \
        [--budget 64 4 5 3] [--floor-margin M] [--cameras max|mean] [--kobj visible|placement] [--render-size 112] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fidelity_summary import table  # noqa: E402
from script_inputs import bank_or_exit, scenes_or_exit  # noqa: E402


def main(argv=None):
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.search.pipeline import SearchBudget, random_valid_summary, run_budget
    from mobipi_pipeline.seeds import search_seeds
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.start_poses import sample_start_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bank", type=Path, required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--budget", type=int, nargs="+", default=[64, 4, 5, 3], help="init iterations batch [refine]")
    ap.add_argument("--floor-margin", type=float, default=None, help="override ScoreConfig.floor_margin")
    ap.add_argument("--render-size", type=int, default=112)
    ap.add_argument("--cameras", choices=["max", "mean"], default=None, help="override ScoreConfig.cameras")
    ap.add_argument("--kobj", choices=["visible", "placement"], default=None, help="override ScoreConfig.kobj")
    ap.add_argument("--random", type=int, default=100, help="random valid poses per search")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if not 3 <= len(a.budget) <= 4:
        sys.exit(f"--budget: expected init iterations batch [refine], got {a.budget}")
    bank = bank_or_exit(a.bank, a.task)
    cfg = ScoreConfig()
    if a.floor_margin is not None:
        cfg = dataclasses.replace(cfg, floor_margin=a.floor_margin)
    if a.cameras is not None:
        cfg = dataclasses.replace(cfg, cameras=a.cameras)
    if a.kobj is not None:
        cfg = dataclasses.replace(cfg, kobj=a.kobj)
    budget = SearchBudget(*a.budget, feasible_init=True)
    dino = DenseDino(load_dinov2())
    specs = scenes_or_exit(a.scenes)  # every key checked before the first scan
    rows = []
    for key, spec in zip(a.scenes, specs):
        occ = quick_occupancy(spec)[0]
        env = KitchenTaskEnv(spec, a.task, camera_names=[])
        env.reset_episode(0)
        renderer = SimRenderer(env, size=a.render_size)
        for seed in search_seeds(a.task, key, a.seeds):
            t = time.perf_counter()
            start = sample_start_pose(spec, a.task, seed=seed, episode=0)
            scorer = PoseScorer(bank, renderer, dino, occ, start, spec.targets[a.task], config=cfg,
                                floor_rect=occ.floor)
            s = run_budget(scorer, spec, a.task, seed, budget, plots=False).summary()
            s.update(random_valid_summary(scorer, spec, a.task, a.random, seed))
            rows.append(s)
            print(f"{a.task} {key} seed {seed}: {s['distance_cm']} cm, {s['yaw_error_deg']} deg, best K "
                  f"{s['best_score']:.3f} (random valid {s['random_valid_median_cm']} cm); at the training pose "
                  f"K {s['training_pose_score']}, code {s['training_pose_code']}; {time.perf_counter() - t:.0f} s",
                  flush=True)
        env.close()
    md = table({a.task: rows})
    print(md)
    if a.out:
        atomic_write_bytes(a.out, md.encode())


if __name__ == "__main__":
    main()
