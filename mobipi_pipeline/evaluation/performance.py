"""Manipulation performance of one policy: success at the training pose and under base-pose noise (the sigma
sweep, in the training scenes, round-robin) and at the training-relative pose of unseen test scenes; the
feasibility fit and its plot. Seeds are derived from ``seed``; the same inputs give the same records."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.evaluation.feasibility import feasibility_plot, fit_feasibility, perturbed_poses
from mobipi_pipeline.evaluation.rollout import evaluate
from mobipi_pipeline.sim.tasks import training_base_pose


def performance_episodes(task, train_specs, test_specs, sigmas, episodes_per_sigma: int, test_episodes: int, seed: int):
    specs, poses, seeds, extra = [], [], [], []
    for si, sigma in enumerate(sigmas):
        for i in range(episodes_per_sigma):
            spec = train_specs[i % len(train_specs)]
            base = training_base_pose(spec, task)
            ep_seed = seed + 1000 * si + i
            specs.append(spec)
            poses.append(perturbed_poses(base, float(sigma), 1, ep_seed)[0])
            seeds.append(ep_seed)
            extra.append({"split": "train", "sigma": float(sigma)})
    for ti, spec in enumerate(test_specs):
        for i in range(test_episodes):
            specs.append(spec)
            poses.append(training_base_pose(spec, task))
            seeds.append(seed + 100_000 + 1000 * ti + i)
            extra.append({"split": "test", "sigma": 0.0})
    return specs, np.asarray(poses), seeds, extra


def measure_performance(checkpoint, task: str, train_specs, test_specs, sigmas, episodes_per_sigma: int,
                        test_episodes: int, seed: int, workers: int = 1, max_steps: int | None = None,
                        progress: bool = True, device: str = "cpu") -> tuple[list[dict], dict, bytes]:
    specs, poses, seeds, extra = performance_episodes(task, train_specs, test_specs, sigmas, episodes_per_sigma,
                                                      test_episodes, seed)
    records = evaluate(checkpoint, task, specs, poses, seeds, workers=workers, max_steps=max_steps, extra=extra,
                       progress=progress, device=device)
    summary, png = summarise(records, task, sigmas)
    summary["max_steps"] = max((int(r["max_steps"]) for r in records), default=None)  # one limit for all here
    return records, summary, png


def summarise(records: list[dict], task: str, sigmas) -> tuple[dict, bytes]:
    train = [r for r in records if r["split"] == "train"]
    test = [r for r in records if r["split"] == "test"]
    k = np.array([sum(r["success"] for r in train if r["sigma"] == s) for s in sigmas], float)
    n = np.array([sum(1 for r in train if r["sigma"] == s) for s in sigmas], float)
    # a sweep of one sigma (e.g. success at the training pose only) has no fit; its points are still plotted
    fit = fit_feasibility(sigmas, k, n) if len(sigmas) >= 2 else None
    png = feasibility_plot(sigmas, k, n, fit, title=f"{task}: spatial feasibility")
    at0 = [r["success"] for r in train if r["sigma"] == 0.0]
    summary = {
        "task": task,
        "success_training_pose": float(np.mean(at0)) if at0 else None, "episodes_training_pose": len(at0),
        "success_test_scenes": float(np.mean([r["success"] for r in test])) if test else None,
        "episodes_test_scenes": len(test),
        "sweep": [{"sigma": float(s), "successes": int(a), "episodes": int(b)} for s, a, b in zip(sigmas, k, n)],
        "fit": fit.to_dict() if fit is not None else {"c0": None, "gamma": None, "phi": None},
    }
    return summary, png
