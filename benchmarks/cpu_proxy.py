"""The benchmark's success table on the CPU, with simulator renders in the splat's place: per task, the task's
demos over the five training layouts, a tiny BeT and the demos' feature bank; then for each test scene, seed
and episode the seeded start pose, each method's chosen pose (Mobi-pi's search scores MuJoCo renders of the
base cameras), navigation on the scene's occupancy grid and the policy's rollout, as ``evaluation_runs`` runs
them. A proxy for the GPU table (splat renders): the score sees the real scene, a perfect reconstruction.

    .venv/bin/python benchmarks/cpu_proxy.py [--tasks close_door turn_on_stove close_drawer] \
        [--scenes test-0 ... test-4] [--seeds 2] [--episodes 2] [--methods mobipi policy_default ...] \
        [--demos 100] [--policy-steps 3000] [--budget 1000 35 5 15] [--acquisition A] [--refinement R] [--workers 2] [--work DIR] [--out DIR]
        [--inputs-only]

Demos, policy and bank are built once per task under ``--work`` (reused while their settings match) from the
library's own steps (``generate_demos``, ``train_and_save``, ``bank_from_demos``); once the policy and bank are
there the demos are not read again, so ``--inputs-only`` on one machine and the episodes on another, carrying
the folder without its demos.hdf5, use the same policy and bank. Writes
``DIR/records.parquet`` and ``DIR/summary.md``: per task and method successes / episodes with a Wilson 95 %
interval, Mobi-pi's ratio to policy_default (the limit this benchmark measures against: the target is >= 0.9
of it, and above nav_to_object), how far each method's chosen poses lie from the training-relative pose, and
where Mobi-pi's failures come from (chosen far from that pose, or the policy failing near it).

``--summarize DIR``: rebuild DIR/summary.md from its records.parquet (no episode runs).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

DEFAULT_TASKS = ("close_door", "turn_on_stove", "close_drawer")
DEFAULT_METHODS = ("mobipi", "policy_default", "nav_to_object", "random_valid")
TARGET_RATIO = 0.9
NEAR_M, NEAR_DEG = 0.05, 5.0  # "near the training pose": the width of the policies' basin on the GPU (issue 30)


def task_inputs(task: str, work: Path, demos: int, steps: int, workers: int, log=print,
                bank_offsets=(0.0, 0.0)) -> tuple[Path, Path]:
    """(policy checkpoint folder, bank file) of ``task``, built under ``work/<task>-<settings hash>/`` if absent;
    a bank with view offsets (cm, deg; ``features/view_offsets.py``) is a file of its own beside the plain one."""
    from mobipi_pipeline.demos.dataset import write_dataset
    from mobipi_pipeline.demos.mimicgen import generate_demos
    from mobipi_pipeline.features.bank import bank_from_demos
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.features.view_offsets import view_offsets
    from mobipi_pipeline.policies.config import preset, with_steps
    from mobipi_pipeline.policies.data import load_training_data
    from mobipi_pipeline.policies.pipeline import train_and_save
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.seeds import partition_seed
    from mobipi_pipeline.sim.layout import TRAIN_SCENES

    settings = {"task": task, "demos": demos, "steps": steps, "policy": "bet tiny", "bank_input": 112}
    folder = work / f"{task}-{hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:8]}"
    folder.mkdir(parents=True, exist_ok=True)
    off = tuple(float(v) for v in bank_offsets)
    bank_name = "bank.pt" if off == (0.0, 0.0) else f"bank_offsets_{off[0]:g}cm_{off[1]:g}deg.pt"
    demos_path, ckpt, bank_path = folder / "demos.hdf5", folder / "policy", folder / bank_name
    built = (ckpt / "policy.json").is_file() and bank_path.is_file()  # the demos are only the inputs of these two
    if not built and not demos_path.is_file():
        t = time.perf_counter()
        rep = generate_demos(task, [load_scene(k) for k in TRAIN_SCENES], demos, seed=partition_seed("proxy", task),
                             workers=workers, progress=True)
        write_dataset(demos_path, task, rep.episodes)
        log(f"{task}: {rep.successes} demos ({rep.attempts} attempts) in {time.perf_counter() - t:.0f} s")
    if not (ckpt / "policy.json").is_file():
        cfg = with_steps(preset("bet", "tiny"), steps)
        s = train_and_save(cfg, load_training_data(demos_path, cfg.encoder.cameras), ckpt, device="cpu")
        log(f"{task}: BeT tiny {s['steps']} steps in {s['seconds']:.0f} s, loss {s['loss_first']:.3f} -> "
            f"{s['loss_last']:.3f}")
    if not bank_path.is_file():
        bank_from_demos(demos_path, DenseDino(load_dinov2(), input_size=112), seed=partition_seed("bank", task),
                        offsets=view_offsets(*off)).save(bank_path)
    (folder / "settings.json").write_text(json.dumps(settings, indent=2) + "\n")
    return ckpt, bank_path


def evaluate_task(task, ckpt, bank_path, scenes, methods, seeds, episodes, budget, workers, horizon, log=print,
                  on_scene=None):
    """Every (scene, seed, episode, method) episode of ``task``: the records, as ``evaluation_runs`` writes them.
    ``on_scene(records)`` sees each scene's records as soon as they are done."""
    from mobipi_pipeline.benchmark.evaluation import evaluation_seeds, run_mobile_evaluation
    from mobipi_pipeline.features.bank import FeatureBank
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    bank = FeatureBank.load(bank_path)
    dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
    records = []
    for key in scenes:
        t = time.perf_counter()
        spec = load_scene(key)
        occ = quick_occupancy(spec)[0]  # one grid per arm band; the default band
        occ_path = bank_path.parent / f"occupancy_{key}.npz"
        occ.to_npz(occ_path)
        env = KitchenTaskEnv(spec, task, camera_names=[])
        env.reset_episode(0)
        try:
            recs = run_mobile_evaluation(task, spec, ckpt, occ, occ_path, None, bank, None, dino, list(methods),
                                         evaluation_seeds(task, key, seeds), episodes, budget, workers=workers,
                                         render_size=bank.dino_input_size, max_steps=horizon, log=lambda _m: None,
                                         renderer=SimRenderer(env, size=bank.dino_input_size))
        finally:
            env.close()
        records += recs
        if on_scene is not None:
            on_scene(recs)
        ok = {m: sum(r["success"] for r in recs if r["method"] == m) for m in methods}
        log(f"{task} {key}: {len(recs)} episodes in {time.perf_counter() - t:.0f} s; successes {ok}")
    return records


def summary(records, tasks, methods) -> str:
    """Markdown: per task, each method's successes with the Wilson 95 % interval, Mobi-pi's ratio to
    policy_default, the chosen poses' median distance to the training-relative pose, and the target's verdict."""
    import numpy as np
    import pandas as pd

    from mobipi_pipeline.benchmark.report import ratio_to_default, success_cell, success_table
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.search.plots import pose_distance
    from mobipi_pipeline.sim.tasks import training_base_pose

    df = pd.DataFrame(records)
    table = success_table(df)
    specs = {k: load_scene(k) for k in df["scene"].unique()}
    lines = ["| task | method | success [Wilson 95 %] | chosen: median cm | chosen: median deg |", "|---|---|---|---|---|"]
    verdicts, diagnoses = [], []
    for task in tasks:
        for m in methods:
            row = table[(table.task == task) & (table.method == m)]
            if row.empty:
                continue
            g = df[(df.task == task) & (df.method == m)]
            pos, yaw = pose_distance(g[["base_x", "base_y", "base_yaw"]].to_numpy(),
                                     np.stack([training_base_pose(specs[s], task) for s in g["scene"]]))
            lines.append(f"| {task} | {m} | {success_cell(row.iloc[0])} | {100 * np.median(pos):.1f} | "
                         f"{np.degrees(np.median(yaw)):.1f} |")
        mob = df[(df.task == task) & (df.method == "mobipi")]
        if len(mob):  # where mobipi's episodes fail: chosen far from the training pose, or the policy itself
            pos, yaw = pose_distance(mob[["base_x", "base_y", "base_yaw"]].to_numpy(),
                                     np.stack([training_base_pose(specs[s], task) for s in mob["scene"]]))
            near = (pos <= NEAR_M) & (yaw <= np.radians(NEAR_DEG))
            fails = ~mob["success"].to_numpy(bool)
            default_ok = {sc: df[(df.task == task) & (df.method == "policy_default") & (df.scene == sc)]["success"]
                          .mean() for sc in mob["scene"].unique()}
            weak = np.array([default_ok.get(sc, np.nan) < 0.5 for sc in mob["scene"]])
            diagnoses.append(
                f"- {task}: mobipi chose within {100 * NEAR_M:.0f} cm / {NEAR_DEG:.0f} deg of the training pose in "
                f"{int(near.sum())}/{len(mob)} episodes ({int((near & ~fails).sum())} succeeded); of its "
                f"{int(fails.sum())} failures {int((fails & ~near).sum())} were farther (the score or the search), "
                f"{int((fails & near).sum())} nearer (the policy), and {int((fails & weak).sum())} in scenes where "
                f"policy_default itself succeeds less than half the time")
        ratio = ratio_to_default(table, task)
        rate = {m: table[(table.task == task) & (table.method == m)]["mean"].sum() for m in ("mobipi", "nav_to_object")}
        met = ratio is not None and ratio >= TARGET_RATIO and rate["mobipi"] > rate["nav_to_object"]
        verdicts.append(f"- {task}: mobipi / policy_default = {'—' if ratio is None else f'{ratio:.2f}'}, "
                        f"mobipi {rate['mobipi']:.2f} vs nav_to_object {rate['nav_to_object']:.2f}: "
                        f"{'target met' if met else 'short of the target'}")
    per_scene = []
    for task in tasks:  # successes per test scene: where a method, or the policy itself, fails
        g = df[df.task == task]
        cols = [m for m in methods if m in set(g["method"])]
        per_scene += ["", f"{task}, successes per scene:", "", "| scene | " + " | ".join(cols) + " |",
                      "|---" * (len(cols) + 1) + "|"]
        for sc in sorted(g["scene"].unique()):
            cells = [f"{int(g[(g.scene == sc) & (g.method == m)]['success'].sum())}/"
                     f"{len(g[(g.scene == sc) & (g.method == m)])}" for m in cols]
            per_scene.append(f"| {sc} | " + " | ".join(cells) + " |")
    return "\n".join(lines + ["", f"Target: mobipi >= {TARGET_RATIO} x policy_default and above nav_to_object.",
                              *verdicts, "", "Where mobipi's episodes failed:", *diagnoses, *per_scene]) + "\n"


def summarize(folders: list[Path], out: Path) -> int:
    """One summary of the records of ``folders`` (each an ``--out`` of this benchmark), written to ``out``."""
    import pandas as pd

    from mobipi_pipeline.evaluation.rollout import write_records
    from mobipi_pipeline.io.data_lake import atomic_write_bytes

    missing = [str(f) for f in folders if not (f / "records.parquet").is_file()]
    if missing:
        print(f"--summarize: no records.parquet in {missing[0]}", file=sys.stderr)
        return 2
    df = pd.concat([pd.read_parquet(f / "records.parquet") for f in folders], ignore_index=True)
    tasks = list(dict.fromkeys(df["task"]))
    methods = [m for m in DEFAULT_METHODS if m in set(df["method"])] + \
        [m for m in dict.fromkeys(df["method"]) if m not in DEFAULT_METHODS]
    out.mkdir(parents=True, exist_ok=True)
    write_records(df.to_dict("records"), out / "records.parquet")
    md = f"CPU proxy (simulator renders), records of {', '.join(str(f) for f in folders)}\n\n" + \
        summary(df.to_dict("records"), tasks, methods)
    atomic_write_bytes(out / "summary.md", md.encode())
    print(md)
    return 0


def main(argv=None) -> int:
    from mobipi_pipeline.benchmark.methods import METHODS, MOBILE_METHODS
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.features.view_offsets import view_offsets
    from mobipi_pipeline.profiles import get_profile
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.search.acquisitions import ACQUISITIONS, REFINEMENTS
    from mobipi_pipeline.search.pipeline import SearchBudget
    from mobipi_pipeline.sim.tasks import TASKS

    small = get_profile("small")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=2, help="episodes (start poses) per scene and seed")
    ap.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS))
    ap.add_argument("--demos", type=int, default=100)
    ap.add_argument("--policy-steps", type=int, default=3000)
    ap.add_argument("--budget", type=int, nargs=4, metavar=("INIT", "ITERS", "BATCH", "REFINE"),
                    default=[small.search_init, small.search_iterations, small.search_batch, small.search_refine],
                    help="the search budget (default: the small profile's)")
    ap.add_argument("--acquisition", default=small.search_acquisition,
                    help="BO's batch acquisition, qucb or greedy_ucb (default: the small profile's)")
    ap.add_argument("--refinement", default=small.search_refinement,
                    help="the refinement's method, compass or trust_region (default: the small profile's)")
    ap.add_argument("--horizon", type=int, default=500, help="step limit of an episode")
    ap.add_argument("--bank-offsets", type=float, nargs=2, default=(0.0, 0.0), metavar=("CM", "DEG"),
                    help="the bank's first views also at +-CM forward / sideways and +-DEG yaw (default 0 0)")
    ap.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 16)))
    ap.add_argument("--work", type=Path, default=Path("data_lake/cpu_proxy/work"),
                    help="cache of each task's demos, policy and bank")
    ap.add_argument("--out", type=Path, default=Path("data_lake/cpu_proxy/results"))
    ap.add_argument("--inputs-only", action="store_true",
                    help="build each task's demos, policy and bank under --work, run no episode (a folder of "
                         "policy/ and bank.pt then evaluates elsewhere without its demos)")
    ap.add_argument("--summarize", type=Path, nargs="+", default=None, metavar="DIR",
                    help="only rebuild the summary from these result folders' records.parquet (into --out)")
    a = ap.parse_args(argv)
    if a.summarize:
        return summarize(a.summarize, a.out)
    # every input checked before any demo or episode
    available = [m for m in METHODS if m not in MOBILE_METHODS and m != "mobipi_policy_encoder"]
    problems = [f"--tasks: unknown task {t!r} (valid: {', '.join(TASKS)})" for t in a.tasks if t not in TASKS]
    problems += [f"--methods: {m!r} is not available here (valid: {', '.join(available)})"
                 for m in a.methods if m not in available]
    for flag, v in (("--seeds", a.seeds), ("--episodes", a.episodes), ("--demos", a.demos),
                    ("--policy-steps", a.policy_steps), ("--horizon", a.horizon), ("--workers", a.workers)):
        if v < 1:
            problems.append(f"{flag}: expected a whole number >= 1, got {v}")
    try:
        for k in a.scenes:
            load_scene(k)
    except InputError as e:
        problems.append(f"--scenes: {e}")
    try:
        view_offsets(*a.bank_offsets)
    except InputError as e:
        problems.append(f"--bank-offsets: {e}")
    if a.acquisition not in ACQUISITIONS:
        problems.append(f"--acquisition: unknown {a.acquisition!r} (valid: {', '.join(ACQUISITIONS)})")
    if a.refinement not in REFINEMENTS:
        problems.append(f"--refinement: unknown {a.refinement!r} (valid: {', '.join(REFINEMENTS)})")
    if problems:
        print(problems[0], file=sys.stderr)
        return 2
    budget = SearchBudget(*a.budget, feasible_init=True, acquisition=a.acquisition, refinement=a.refinement)
    t0 = time.perf_counter()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus; tasks {a.tasks}, "
          f"{len(a.scenes)} scenes x {a.seeds} seeds x {a.episodes} episodes per method, budget {a.budget}", flush=True)

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    from mobipi_pipeline.evaluation.rollout import write_records
    from mobipi_pipeline.io.data_lake import atomic_write_bytes

    records = []
    if not a.inputs_only:
        a.out.mkdir(parents=True, exist_ok=True)

    def keep(recs):  # records.parquet after every scene: a run cut short keeps what it did (--summarize reads it)
        records.extend(recs)
        write_records(records, a.out / "records.parquet")

    for task in a.tasks:
        ckpt, bank = task_inputs(task, a.work, a.demos, a.policy_steps, a.workers, log, a.bank_offsets)
        log(f"{task}: inputs in {ckpt.parent}")
        if a.inputs_only:
            continue
        evaluate_task(task, ckpt, bank, a.scenes, a.methods, a.seeds, a.episodes, budget, a.workers, a.horizon, log,
                      on_scene=keep)
    if a.inputs_only:
        return 0
    md = (f"CPU proxy (simulator renders): {len(a.scenes)} test scenes x {a.seeds} seeds x {a.episodes} episodes "
          f"per method, step limit {a.horizon}, search budget {a.budget}, {a.demos} demos and a {a.policy_steps}-step "
          f"tiny BeT per task, bank view offsets {a.bank_offsets[0]:g} cm / {a.bank_offsets[1]:g} deg; {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"{time.perf_counter() - t0:.0f} s\n\n" + summary(records, a.tasks, a.methods))
    atomic_write_bytes(a.out / "summary.md", md.encode())
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
