"""Mobile evaluation of one task in one test scene: for every seed and episode a start pose (seeded by
(seed, episode), the same for every method), every method's chosen pose, then navigation + the policy."""

from __future__ import annotations

import time

import numpy as np

from mobipi_pipeline.benchmark.methods import MethodContext, choose
from mobipi_pipeline.evaluation.rollout import evaluate
from mobipi_pipeline.sim.start_poses import sample_start_pose


def run_mobile_evaluation(task: str, spec, checkpoint, occupancy, occupancy_path, splat_dir, bank, bank_frames,
                          dino, methods, seeds, episodes: int, search_budget, workers: int = 1, render_size: int = 224,
                          max_steps: int | None = None, progress: bool = True, log=print) -> list[dict]:
    starts, chosen, ep_seeds, extra = [], [], [], []
    cache: dict = {}
    for seed in seeds:
        for e in range(episodes):
            start = sample_start_pose(spec, task, seed=int(seed), episode=e)
            for m in methods:
                ctx = MethodContext(task=task, spec=spec, start_pose=start, seed=int(seed) * 1000 + e,
                                    occupancy=occupancy, splat_dir=splat_dir, bank=bank, bank_frames=bank_frames,
                                    dino=dino, policy_checkpoint=checkpoint, search_budget=tuple(search_budget),
                                    render_size=render_size, cache=cache)
                t = time.perf_counter()
                p = choose(m, ctx)
                dt = time.perf_counter() - t
                log(f"{task} {spec.key} seed {seed} episode {e}: {m} -> {np.round(p.pose, 3).tolist()} ({dt:.1f} s)")
                starts.append(start)
                chosen.append(p.pose)
                ep_seeds.append(int(seed) * 1000 + e)
                extra.append({"method": m, "eval_seed": int(seed), "eval_episode": e, "choice_seconds": dt,
                              "choice_score": float(p.info.get("score", np.nan))})
    return evaluate(checkpoint, task, spec, np.asarray(chosen), ep_seeds, workers=workers, max_steps=max_steps,
                    extra=extra, progress=progress, start_poses=starts, occupancy=str(occupancy_path))
