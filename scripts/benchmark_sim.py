"""The benchmark's success table on the CPU, with simulator renders in place of the splats: for each test
scene, seed and episode the seeded start pose, each method's chosen pose (the search methods score MuJoCo
renders of the base cameras), then navigation on a scanned occupancy grid and the policy's rollout, as the
``evaluation_runs`` asset runs them. A proxy for issue 7's GPU table where no GPU is: the score sees the real
scene rather than a trained splat, so it shows what the method does with a perfect reconstruction.

    python scripts/benchmark_sim.py --checkpoint DIR --bank FILE.pt --task close_door --scenes test-0 test-1 \
        [--seeds 2] [--episodes 2] [--methods mobipi policy_default ...] [--budget 128 8 5 5] \
        [--render-size 112] [--horizon 500] [--workers 2] --out DIR

Writes ``DIR/records.parquet`` (one row per episode) and ``DIR/summary.md`` (successes per method and scene,
and how far each method's chosen poses lie from the training-relative pose).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from script_inputs import bank_or_exit, scenes_or_exit  # noqa: E402

DEFAULT_METHODS = ("mobipi", "policy_default", "policy_perturb_5cm", "nav_to_object", "random_valid")


def summary_table(records, task: str, specs: dict) -> str:
    """Markdown: per method, successes per scene and in all, and the median distance of its chosen poses
    from the training-relative pose (cm, deg)."""
    from mobipi_pipeline.search.plots import pose_distance
    from mobipi_pipeline.sim.tasks import training_base_pose

    scenes = list(dict.fromkeys(r["scene"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    head = ["method"] + scenes + ["all", "chosen: median cm", "chosen: median deg", "unreachable"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods:
        mine = [r for r in records if r["method"] == m]
        cells = []
        for s in scenes:
            ok = [r["success"] for r in mine if r["scene"] == s]
            cells.append(f"{sum(ok)}/{len(ok)}")
        pos, yaw = pose_distance([(r["base_x"], r["base_y"], r["base_yaw"]) for r in mine],
                                 [training_base_pose(specs[r["scene"]], task) for r in mine])
        cm, deg = 100 * pos, np.degrees(yaw)
        n_ok = sum(r["success"] for r in mine)
        lines.append("| " + " | ".join([m] + cells + [f"{n_ok}/{len(mine)} ({n_ok / len(mine):.0%})",
                                                       f"{np.median(cm):.1f}", f"{np.median(deg):.1f}",
                                                       str(sum(bool(r.get("nav_unreachable")) for r in mine))]) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    from mobipi_pipeline.benchmark.evaluation import evaluation_seeds, run_mobile_evaluation
    from mobipi_pipeline.benchmark.methods import METHODS, MOBILE_METHODS
    from mobipi_pipeline.evaluation.rollout import write_records
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.policies.checkpoint import CheckpointError, read_policy_meta
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.search.pipeline import SearchBudget
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True, help="the arm policy's checkpoint folder")
    ap.add_argument("--bank", type=Path, required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=2, help="episodes (start poses) per scene and seed")
    ap.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS))
    ap.add_argument("--budget", type=int, nargs="+", default=[128, 8, 5, 5], help="init iterations batch [refine]")
    ap.add_argument("--render-size", type=int, default=112)
    ap.add_argument("--horizon", type=int, default=500, help="step limit of an episode")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if not 3 <= len(a.budget) <= 4:
        sys.exit(f"--budget: expected init iterations batch [refine], got {a.budget}")
    # not here: mobile methods (a mobile policy) and the policy-encoder ablation (the demos' first frames)
    available = [m for m in METHODS if m not in MOBILE_METHODS and m != "mobipi_policy_encoder"]
    bad = [m for m in a.methods if m not in available]
    if bad:
        sys.exit(f"--methods: {bad} not available here (valid: {', '.join(available)})")
    for flag, v in (("--seeds", a.seeds), ("--episodes", a.episodes), ("--horizon", a.horizon),
                    ("--workers", a.workers), ("--render-size", a.render_size)):
        if v < 1:
            sys.exit(f"{flag}: expected a whole number >= 1, got {v}")
    try:
        meta = read_policy_meta(a.checkpoint)
    except CheckpointError as e:
        sys.exit(f"--checkpoint: {e}")
    if meta.get("task") != a.task:
        sys.exit(f"--checkpoint: {a.checkpoint} is a {meta.get('task')!r} policy, not {a.task!r}")
    bank = bank_or_exit(a.bank, a.task)
    specs = dict(zip(a.scenes, scenes_or_exit(a.scenes)))  # every key checked before the first scan
    budget = SearchBudget(*a.budget, feasible_init=True)
    dino = DenseDino(load_dinov2())
    a.out.mkdir(parents=True, exist_ok=True)
    records, t0 = [], time.perf_counter()
    for key, spec in specs.items():
        t = time.perf_counter()
        occ = quick_occupancy(spec)[0]
        occ_path = a.out / "occupancy" / f"{key}.npz"
        occ_path.parent.mkdir(exist_ok=True)
        occ.to_npz(occ_path)
        env = KitchenTaskEnv(spec, a.task, camera_names=[])
        env.reset_episode(0)
        seeds = evaluation_seeds(a.task, key, a.seeds)
        try:
            recs = run_mobile_evaluation(a.task, spec, a.checkpoint, occ, occ_path, None, bank, None, dino,
                                         a.methods, seeds, a.episodes, budget, workers=a.workers,
                                         render_size=a.render_size, max_steps=a.horizon,
                                         renderer=SimRenderer(env, size=a.render_size))
        finally:
            env.close()
        records += recs
        ok = {m: sum(r["success"] for r in recs if r["method"] == m) for m in a.methods}
        print(f"{a.task} {key}: {len(recs)} episodes in {time.perf_counter() - t:.0f} s; successes {ok}", flush=True)
    write_records(records, a.out / "records.parquet")
    md = (f"{a.task}: {len(specs)} scenes x {a.seeds} seeds x {a.episodes} episodes per method, step limit "
          f"{a.horizon}, search budget {a.budget}, renders {a.render_size} px; {time.perf_counter() - t0:.0f} s\n\n"
          + summary_table(records, a.task, specs))
    atomic_write_bytes(a.out / "summary.md", md.encode())
    print(md)


if __name__ == "__main__":
    main()
