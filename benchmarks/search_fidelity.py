"""Fidelity of the pose search: does the search reach K's peak, and how close to the training-relative pose
does it land? Two modes:

- run (CPU proxy): for each test scene and seed, the seeded start pose, a scan -> occupancy grid, K(p) on
  MuJoCo renders of the base cameras in the splat's place, the BO search under a profile's budget (default
  ``small``), and random valid poses; then the table.
- ``--summarize DIR``: the same table from search records already written, by the lake's
  ``pose_optimisation_runs/<scene>/<task>/runs.json``, a device run's ``search_test-*/search.json``, or an
  earlier run's ``<out>.fidelity.json`` (written beside ``--out``).

The table gives, per task, the median distance of the chosen pose to the training-relative pose beside the
random valid poses', and the share of searches whose best K reaches K(training pose) - 0.01 (issue 30's bar:
90 %), then one row per search.

    python benchmarks/search_fidelity.py --bank FILE.pt --task turn_on_stove --scenes test-0 test-1 --seeds 2 \
        [--profile small | --budget INIT ITERS BATCH REFINE] [--floor-margin M] [--cameras max|mean] \
        [--kobj visible|placement] [--render-size 112] [--acquisition qucb|greedy_ucb]
        [--refinement compass|trust_region] [--out FILE.md]
        [--histories DIR]
    python benchmarks/search_fidelity.py --summarize DIR [--out FILE.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from harness import bank_or_exit, fail, scenes_or_exit, table_header, table_row

REACH_TARGET = 0.9  # issue 30: at least 90 % of searches reach K(training pose) - 0.01


def load_runs(root: Path) -> dict[str, list[dict]]:
    by_task: dict[str, dict[tuple, dict]] = defaultdict(dict)
    for f in [*sorted(root.glob("search_test-*/search.json")), *sorted(root.glob("*.fidelity.json"))]:
        for r in json.loads(f.read_text()):
            by_task[r["task"]].setdefault((r["scene"], r["seed"]), r)
    for f in sorted(root.glob("**/pose_optimisation_runs/*/*/runs.json")):
        scene, task = f.parent.parent.name, f.parent.name
        for r in json.loads(f.read_text()):
            by_task[task].setdefault((scene, r["seed"]), {**r, "task": task, "scene": scene})
    return {t: list(v.values()) for t, v in by_task.items()}


def med(rows, key, digits: int = 1):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return (round(float(np.median(vals)), digits) if vals else None), len(vals)


def table(by_task: dict[str, list[dict]]) -> str:
    lines = table_header(["task", "searches (scenes x seeds)", "chosen: median cm", "chosen: median deg",
                          "random valid: median cm", "random valid: median deg", "median best K",
                          "best K below K(training pose)", "reaches K(training pose) - 0.01"])
    for task, rows in sorted(by_task.items()):
        scenes = sorted({r["scene"] for r in rows})
        cm, n = med(rows, "distance_cm")
        deg, _ = med(rows, "yaw_error_deg")
        rcm, _ = med(rows, "random_valid_median_cm")
        rdeg, _ = med(rows, "random_valid_median_yaw_deg")
        k, _ = med(rows, "best_score", 3)
        known = [r for r in rows if r.get("training_pose_score") is not None]
        below = sum(r["best_score"] < r["training_pose_score"] for r in known)
        flags = [reaches(r) for r in rows]
        judged = [f for f in flags if f is not None]
        lines.append(table_row([
            task, f"{n} ({len(scenes)} x {n // max(len(scenes), 1)})", cm, deg, rcm, rdeg, k,
            f"{below} of {len(known)}" if known else "—",
            f"{sum(judged)} of {len(judged)} ({sum(judged) / len(judged):.0%}; target {REACH_TARGET:.0%})"
            if judged else "—"]))
    lines += ["", "A search whose best K is below K at the training pose missed a better pose (the search's shortfall);",
              "one at or above it found the score's optimum elsewhere (the score's shortfall).", ""]
    lines += table_header(["task", "scene", "seed", "chosen cm", "chosen deg", "random valid median cm", "best K",
                           "K(training pose)", "reaches it", "evals", "s"])
    for task, rows in sorted(by_task.items()):
        for r in sorted(rows, key=lambda r: (r["scene"], r["seed"])):
            lines.append(table_row([task, r["scene"], r["seed"], r["distance_cm"], r["yaw_error_deg"],
                                    r.get("random_valid_median_cm"), round(r["best_score"], 3), _train_k(r),
                                    _yes_no(reaches(r)), r["evaluations"], r["seconds"]]))
    return "\n".join(lines) + "\n"


def reaches(r: dict) -> bool | None:
    """A search record's ``reaches_training_k`` (``SearchRun.reaches_training_k``), recomputed for records
    written before it existed; None where the training-relative pose was not scored or fails a check."""
    if "reaches_training_k" in r:
        return r["reaches_training_k"]
    from mobipi_pipeline.search.pipeline import REACH_TOLERANCE

    if r.get("training_pose_score") is None or r.get("training_pose_code"):
        return None
    return r["best_score"] >= r["training_pose_score"] - REACH_TOLERANCE


def _yes_no(v: bool | None) -> str:
    return "—" if v is None else ("yes" if v else "no")


def _train_k(r: dict) -> str:
    """K at the training-relative pose, or the code that rejected it (older records: '—')."""
    if r.get("training_pose_score") is None:
        return "—"
    return f"{r['training_pose_score']:.3f}" if not r.get("training_pose_code") else f"code {r['training_pose_code']}"


def main(argv=None):
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.search.pipeline import SearchBudget, random_valid_summary, run_budget
    from mobipi_pipeline.seeds import search_seeds
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.start_poses import sample_start_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summarize", type=Path, default=None, metavar="DIR", help="tabulate search records under DIR")
    ap.add_argument("--bank", type=Path)
    ap.add_argument("--task")
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--profile", default="small", help="the profile whose search budget to use (default small)")
    ap.add_argument("--budget", type=int, nargs=4, default=None, metavar=("INIT", "ITERS", "BATCH", "REFINE"),
                    help="a budget instead of the profile's (feasible initial design)")
    ap.add_argument("--acquisition", default=None, help="BO's batch acquisition, qucb or greedy_ucb (default: the "
                    "profile's)")
    ap.add_argument("--refinement", default=None, help="the refinement's method, compass or trust_region (default: "
                    "the profile's)")
    ap.add_argument("--floor-margin", type=float, default=None, help="override ScoreConfig.floor_margin")
    ap.add_argument("--render-size", type=int, default=112)
    ap.add_argument("--cameras", choices=["max", "mean"], default=None, help="override ScoreConfig.cameras")
    ap.add_argument("--kobj", choices=["visible", "placement"], default=None, help="override ScoreConfig.kobj")
    ap.add_argument("--random", type=int, default=100, help="random valid poses per search")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--histories", type=Path, default=None, metavar="DIR",
                    help="also write each search's evaluated poses and scores (<scene>/history_seed<K>.npz) here")
    a = ap.parse_args(argv)
    if a.summarize is not None:
        return summarize(a.summarize, a.out)
    if a.bank is None or a.task is None:
        fail("--bank and --task are needed to run searches (or --summarize DIR to tabulate records)")
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.profiles import get_profile

    try:
        budget = SearchBudget.of(get_profile(a.profile))
    except InputError as e:
        fail(f"--profile: {e}")
    if a.budget is not None:
        if min(a.budget) < 0 or a.budget[0] < 1 or a.budget[2] < 1:
            fail(f"--budget: expected INIT >= 1, ITERS >= 0, BATCH >= 1, REFINE >= 0, got {a.budget}")
        budget = SearchBudget(*a.budget, feasible_init=True, acquisition=budget.acquisition,
                              refinement=budget.refinement)
    if a.acquisition is not None:
        try:
            budget = dataclasses.replace(budget, acquisition=a.acquisition)
        except InputError as e:
            fail(f"--acquisition: {e}")
    if a.refinement is not None:
        try:
            budget = dataclasses.replace(budget, refinement=a.refinement)
        except InputError as e:
            fail(f"--refinement: {e}")
    bank = bank_or_exit(a.bank, a.task)
    cfg = ScoreConfig()
    if a.floor_margin is not None:
        cfg = dataclasses.replace(cfg, floor_margin=a.floor_margin)
    if a.cameras is not None:
        cfg = dataclasses.replace(cfg, cameras=a.cameras)
    if a.kobj is not None:
        cfg = dataclasses.replace(cfg, kobj=a.kobj)
    print(f"budget: {budget.init} + {budget.iterations} x {budget.batch} + {budget.refine} x {budget.batch} "
          f"refinement ({budget.refinement}), feasible initial design {budget.feasible_init}, acquisition "
          f"{budget.acquisition}", flush=True)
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
                                floor_rect=occ.seen_floor)
            run = run_budget(scorer, spec, a.task, seed, budget, plots=False)
            if a.histories is not None:
                (a.histories / key).mkdir(parents=True, exist_ok=True)
                run.save(a.histories / key)
            s = run.summary()
            s.update(random_valid_summary(scorer, spec, a.task, a.random, seed))
            rows.append(s)
            print(f"{a.task} {key} seed {seed}: {s['distance_cm']} cm, {s['yaw_error_deg']} deg, best K "
                  f"{s['best_score']:.3f} (random valid {s['random_valid_median_cm']} cm); at the training pose "
                  f"K {s['training_pose_score']}, code {s['training_pose_code']}; {time.perf_counter() - t:.0f} s",
                  flush=True)
        env.close()
    _write(table({a.task: rows}), a.out, rows)
    return 0


def summarize(folder: Path, out: Path | None) -> int:
    if not folder.is_dir():
        fail(f"--summarize: {folder} is not a folder")
    by_task = load_runs(folder)
    if not by_task:
        fail(f"--summarize: no search records under {folder} (pose_optimisation_runs/<scene>/<task>/runs.json, "
             "search_test-*/search.json or *.fidelity.json)")
    _write(table(by_task), out)
    return 0


def _write(md: str, out: Path | None, rows: list[dict] | None = None) -> None:
    """Print the table; with ``out``, write it there, and ``rows`` (the per-search records, which --summarize
    reads back) beside it as ``<out stem>.fidelity.json``."""
    print(md)
    if out:
        from mobipi_pipeline.io.data_lake import atomic_write_bytes

        atomic_write_bytes(out, md.encode())
        if rows is not None:
            atomic_write_bytes(out.with_name(out.stem + ".fidelity.json"),
                               json.dumps(rows, indent=1, default=float).encode())


if __name__ == "__main__":
    raise SystemExit(main())
