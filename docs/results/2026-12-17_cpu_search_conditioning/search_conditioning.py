"""How many initial poses the search's GP conditions on (``bayes_opt_search(condition_points=...)``): where each
search lands and what its acquisition costs, per setting and seed.

    .venv/bin/python benchmarks/search_conditioning.py [--budget 1000 40 5 10] [--points all 512 256]
        [--seeds 0 1 2 3 4 5] [--uniform]            # closed-form score: seconds a search on a CPU
    .venv/bin/python benchmarks/search_conditioning.py --sim [--scene test-1] [--seeds 0 1]   # K(p), sim renders
    ... --points 256 --acq-maxiters none 20     # also the acquisition's L-BFGS-B cap, each setting x each cap

The default score is closed-form and shaped like K(p). Outside a band in front of the "counter" and 0.9 rad of
the start heading it is 0, with code -1 (rejected, like the cone and collision checks). Inside it is 0.3 plus
the larger of three bumps, each 0.18 m and 0.25 rad wide: 0.9 at the "training pose" and 0.78 at two secondary
modes 1.1-1.2 m along the counter (the stove's tiny bank has such modes, see NOTES). By default the initial
design is drawn inside the valid region, as the smoke and small profiles do. ``--uniform`` draws it from the
whole box, as the paper does.

``--sim`` scores real K(p) (K_id x K_place) on MuJoCo renders (112^2) of one test scene. The bank is the test
suite's: the reset views of the three training layouts. Scores are memoised, so every setting sees the same
initial design. On a 2-core CPU a seed's 1,000 initial poses take ~5 min, and each setting's search ~1 min
after that. "all" is the GP conditioned on every initial pose.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

PEAK = np.array([2.0, 2.6, 1.4])                                          # the closed form's "training pose"
MODES = ((PEAK, 0.9), (np.array([0.9, 2.6, 1.5]), 0.78), (np.array([3.2, 2.5, 1.7]), 0.78))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def closed_form(P: np.ndarray) -> SimpleNamespace:
    valid = (P[:, 1] > 1.2) & (P[:, 1] < 2.9) & (np.abs(_wrap(P[:, 2] - 1.5)) < 0.9)
    bump = np.zeros(len(P))
    for c, h in MODES:
        z = ((P[:, :2] - c[:2]) ** 2).sum(1) / (2 * 0.18 ** 2) + _wrap(P[:, 2] - c[2]) ** 2 / (2 * 0.25 ** 2)
        bump = np.maximum(bump, h * np.exp(-z))
    return SimpleNamespace(scores=np.where(valid, 0.3 + bump, 0.0), codes=np.where(valid, 0, -1))


def memoised(fn):
    """``fn`` with every pose's result kept, so settings that propose the same poses score them once."""
    memo = {}

    def score(P):
        keys = [p.tobytes() for p in P]
        todo = [i for i, k in enumerate(keys) if k not in memo]
        if todo:
            r = fn(P[todo])
            memo.update((keys[i], (s, c)) for i, s, c in zip(todo, r.scores, r.codes))
        return SimpleNamespace(scores=np.array([memo[k][0] for k in keys]), codes=np.array([memo[k][1] for k in keys]))
    return score


def sim_problem(scene: str, task: str = "turn_on_stove"):
    """(scorer factory by seed, floor rectangle, training-relative pose) for K(p) on simulator renders."""
    import tempfile
    from pathlib import Path

    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.features.reset_view_bank import reset_view_bank
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy
    from mobipi_pipeline.scans.scan import capture_scan
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.score.kscore import PoseScorer
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.start_poses import sample_start_pose
    from mobipi_pipeline.sim.tasks import training_base_pose

    dino = DenseDino(load_dinov2())
    bank = reset_view_bank([load_scene(k) for k in ("train-0", "train-1", "train-2")], task, dino, dim=64,
                           phrase="bench")
    spec = load_scene(scene)
    with tempfile.TemporaryDirectory() as tmp:
        capture_scan(spec, Path(tmp), positions=16, size=64, seed=0)
        occ = build_occupancy(read_scan(Path(tmp)))
    env = KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(0)
    floor = (0.0, 0.0, spec.width, spec.depth)

    def scorer(seed: int):
        start = sample_start_pose(spec, task, seed=seed, episode=0)
        return PoseScorer(bank, SimRenderer(env, size=112), dino, occ, start, spec.targets[task], floor_rect=floor)
    return scorer, floor, training_base_pose(spec, task)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, nargs="+", default=[1000, 40, 5, 10], help="init iterations batch [refine]")
    ap.add_argument("--points", nargs="+", default=["all", "512", "256"], help="condition_points settings")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="default: 0-5, with --sim 0 1")
    ap.add_argument("--uniform", action="store_true", help="initial design over the whole box (the paper's)")
    ap.add_argument("--sim", action="store_true", help="K(p) on simulator renders instead of the closed form")
    ap.add_argument("--scene", default="test-1")
    ap.add_argument("--acq-maxiters", nargs="+", default=["none"],
                    help="L-BFGS-B iteration caps of the acquisition ('none' = BoTorch's), each with every --points")
    a = ap.parse_args(argv)
    if not 3 <= len(a.budget) <= 4:
        sys.exit(f"--budget: expected init iterations batch [refine], got {a.budget}")
    if not all(p == "all" or (p.isdigit() and int(p) >= 1) for p in a.points):
        sys.exit(f"--points: expected 'all' or whole numbers >= 1, got {a.points}")
    points = [None if p == "all" else int(p) for p in a.points]
    if not all(m == "none" or (m.isdigit() and int(m) >= 1) for m in a.acq_maxiters):
        sys.exit(f"--acq-maxiters: expected 'none' or whole numbers >= 1, got {a.acq_maxiters}")
    caps = [None if m == "none" else int(m) for m in a.acq_maxiters]
    settings = [(cp, cap) for cp in points for cap in caps]
    init, iters, batch, refine = (list(a.budget) + [0])[:4]
    import torch

    from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds

    print(f"{os.cpu_count()} cpus, torch threads {torch.get_num_threads()}; budget {init} + {iters} x {batch} "
          f"+ {refine} x {batch} refinement; score {'K(p), sim renders of ' + a.scene if a.sim else 'closed form'}")
    make, floor, goal, start_yaw = (None, (0.0, 0.0, 4.0, 3.0), PEAK, 1.5)
    if a.sim:
        make, floor, goal = sim_problem(a.scene)
    rows = []
    for seed in a.seeds if a.seeds is not None else ([0, 1] if a.sim else list(range(6))):
        sc = make(seed) if make else None
        score = memoised(sc if sc else closed_form)
        feasible = None if a.uniform else ((lambda P: sc.cheap_codes(P) == 0) if sc else (lambda P: closed_form(P).codes == 0))
        bounds = pose_bounds(floor, float(sc.start[2]) if sc else start_yaw)
        for cp, cap in settings:
            t = time.perf_counter()
            r = bayes_opt_search(score, bounds, init, iters, batch, seed, refine=refine, feasible=feasible,
                                 condition_points=cp, gp_device="cpu", acq_maxiter=cap)
            row = {"seed": seed, "points": cp or "all", "acq_maxiter": cap or "none",
                   "cm": round(100 * float(np.linalg.norm(r.best_pose[:2] - goal[:2])), 1),
                   "deg": round(float(np.degrees(abs(_wrap(r.best_pose[2] - goal[2])))), 1), "best": round(r.best_score, 4),
                   "best_initial": round(float(r.scores[r.iteration == 0].max()), 4),
                   "acquisition_s": r.extra["seconds_acquisition"], "fit_s": r.extra["seconds_fit"],
                   "wall_s": round(time.perf_counter() - t, 1)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print("\n| condition_points | acq_maxiter | searches | median distance | median yaw error | median best K | "
          "median acquisition |")
    print("|---|---|---|---|---|---|---|")
    for cp, cap in settings:
        rs = [r for r in rows if r["points"] == (cp or "all") and r["acq_maxiter"] == (cap or "none")]
        med = {k: float(np.median([r[k] for r in rs])) for k in ("cm", "deg", "best", "acquisition_s")}
        print(f"| {cp or 'all'} | {cap or 'none'} | {len(rs)} | {med['cm']:.1f} cm | {med['deg']:.1f} deg | "
              f"{med['best']:.4f} | {med['acquisition_s']:.1f} s |")


if __name__ == "__main__":
    main()
