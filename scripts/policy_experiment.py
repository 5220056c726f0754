"""Issue 4's end-to-end policy experiment without Dagster (for a GPU machine that has no Dagster/MLflow):
MimicGen demos -> policy training -> manipulation performance, with the same library calls, seeds and
data-lake layout as the assets ``mimicgen_demos``, ``<algo>_policy`` and ``manipulation_performance``.

    python scripts/policy_experiment.py --profile small --tasks close_drawer turn_on_stove --stage demos
    python scripts/policy_experiment.py --profile small --tasks close_drawer turn_on_stove --stage train
    python scripts/policy_experiment.py --profile small --tasks close_drawer turn_on_stove --stage eval --out DIR
    # bc_with_nav: mobile demos (after scene_experiment.py --stage scene --no-splat --scenes train-0 ...), policy
    python scripts/policy_experiment.py --profile small --tasks close_drawer --stage nav-demos
    python scripts/policy_experiment.py --profile small --tasks close_drawer --stage train-bc --device cuda

Each stage skips what already exists in the data lake; a summary JSON per stage goes to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mobipi_pipeline.seeds import partition_seed  # noqa: E402
from mobipi_pipeline.io.data_lake import DataLake  # noqa: E402
from mobipi_pipeline.profiles import get_profile  # noqa: E402
from mobipi_pipeline.sim.layout import scene_for_key  # noqa: E402


def demos(lake, profile, task, workers):
    from mobipi_pipeline.demos.dataset import write_dataset
    from mobipi_pipeline.demos.mimicgen import generate_demos

    path = lake.path("mimicgen_demos", task) / "demos.hdf5"
    if path.exists():
        return {"task": task, "skipped": True}
    specs = [scene_for_key(k) for k in profile.train_scenes]
    seed = partition_seed("mimicgen_demos", task)
    rep = generate_demos(task, specs, profile.demos_per_task, seed=seed, workers=workers,
                         camera_size=profile.camera_size, progress=True)
    with lake.writing("mimicgen_demos", task) as tmp:
        write_dataset(tmp / "demos.hdf5", task, rep.episodes, camera_size=profile.camera_size,
                      extra_attrs={"generator": "mobipi mimicgen", "seed": seed})
    return {"task": task, "demos": rep.successes, "attempts": rep.attempts, "seconds": round(rep.seconds, 1),
            "workers": workers}


def nav_demos(lake, profile, task, workers):
    """The ``mimicgen_nav_demos`` asset's demos (needs the training layouts' occupancy grids in the lake)."""
    from mobipi_pipeline.demos.dataset import write_dataset
    from mobipi_pipeline.demos.mimicgen import generate_demos

    path = lake.path("mimicgen_nav_demos", task) / "demos.hdf5"
    if path.exists():
        return {"task": task, "skipped": True}
    specs = [scene_for_key(k) for k in profile.train_scenes]
    occ = {k: str(lake.require("occupancy_maps", k, "occupancy.npz")) for k in profile.train_scenes}
    seed = partition_seed("mimicgen_nav_demos", task)
    rep = generate_demos(task, specs, profile.nav_demos_per_task, seed=seed, workers=workers,
                         camera_size=profile.camera_size, progress=True, occupancy=occ)
    with lake.writing("mimicgen_nav_demos", task) as tmp:
        write_dataset(tmp / "demos.hdf5", task, rep.episodes, camera_size=profile.camera_size,
                      extra_attrs={"generator": "mobipi mimicgen mobile", "seed": seed})
    return {"task": task, "demos": rep.successes, "attempts": rep.attempts, "seconds": round(rep.seconds, 1),
            "workers": workers}


def train(lake, profile, task, algo, device, steps=None, name=None, demos_asset="mimicgen_demos", color_jitter=None):
    from mobipi_pipeline.policies.config import preset, with_steps
    from mobipi_pipeline.policies.data import load_training_data
    from mobipi_pipeline.policies.pipeline import train_and_save

    name = name or f"{algo}_policy"
    if (lake.path(name, task) / "checkpoint" / "policy.json").exists():
        return {"task": task, "skipped": True}
    cfg = with_steps(preset(algo, profile.policy_size), steps or profile.policy_train_steps)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, seed=partition_seed(name, task)))
    if color_jitter is not None:
        from mobipi_pipeline.policies.config import with_augment

        cfg = with_augment(cfg, tuple(cfg.encoder.augment) + ("color",), color_jitter)
    t = time.perf_counter()
    data = load_training_data(lake.require(demos_asset, task, "demos.hdf5"), cfg.encoder.cameras)
    load_s = time.perf_counter() - t
    with lake.writing(name, task) as tmp:
        summary = train_and_save(cfg, data, tmp / "checkpoint", device=device, progress=True)
    return {"task": task, "algo": algo, "load_seconds": round(load_s, 1), **summary}


def evaluate_task(lake, profile, task, algo, workers, device, out: Path):
    from mobipi_pipeline.evaluation.performance import measure_performance
    from mobipi_pipeline.evaluation.rollout import write_records

    ckpt = lake.require(f"{algo}_policy", task, "checkpoint/policy.json").parent
    t = time.perf_counter()
    records, summary, png = measure_performance(
        ckpt, task, [scene_for_key(k) for k in profile.train_scenes], [scene_for_key(k) for k in profile.test_scenes],
        profile.feasibility_sigmas, profile.feasibility_episodes, profile.eval_episodes * profile.eval_seeds,
        seed=partition_seed("manipulation_performance", task), workers=workers, device=device)
    summary["seconds"] = round(time.perf_counter() - t, 1)
    summary["env_steps"] = int(sum(r["steps"] for r in records))
    out.mkdir(parents=True, exist_ok=True)
    write_records(records, out / f"records_{task}.parquet")
    (out / f"feasibility_{task}.png").write_bytes(png)
    return summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="small")
    ap.add_argument("--tasks", nargs="+", required=True)
    ap.add_argument("--algo", default=None)
    ap.add_argument("--stage", choices=["demos", "nav-demos", "train", "train-one", "train-bc", "eval"], required=True)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--eval-device", default="cpu")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--out", default="policy_experiment_out")
    ap.add_argument("--demos", type=int, default=None, help="override: demos per task")
    ap.add_argument("--nav-demos", type=int, default=None, help="override: mobile demos per task (bc_with_nav)")
    ap.add_argument("--size", default=None, help="override: policy size preset")
    ap.add_argument("--color-jitter", type=float, default=None, help="override: training colour augmentation")
    ap.add_argument("--episodes-per-sigma", type=int, default=None, help="override: feasibility episodes per sigma")
    ap.add_argument("--sigmas", type=float, nargs="+", default=None, help="override: feasibility sigmas")
    ap.add_argument("--test-episodes", type=int, default=None, help="override: episodes per test scene")
    ap.add_argument("--name", default=None, help="data-lake profile folder for a run with overrides")
    a = ap.parse_args()
    profile = get_profile(a.profile)
    over = {k: v for k, v in {"demos_per_task": a.demos, "policy_size": a.size, "nav_demos_per_task": a.nav_demos,
                              "feasibility_episodes": a.episodes_per_sigma,
                              "feasibility_sigmas": tuple(a.sigmas) if a.sigmas else None}.items() if v is not None}
    if a.test_episodes is not None:
        over.update(eval_episodes=a.test_episodes, eval_seeds=1)
    if over:
        profile = dataclasses.replace(profile, name=a.name or f"{profile.name}-custom", **over)
        print(f"profile {profile.name}: {a.profile} with {over}")
    algo = a.algo or profile.policy_algo
    lake = DataLake(None)
    lake = DataLake(lake.root / profile.name)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res = []
    if a.stage == "demos":
        res = [demos(lake, profile, t, a.workers) for t in a.tasks]
    elif a.stage == "nav-demos":
        res = [nav_demos(lake, profile, t, a.workers) for t in a.tasks]
    elif a.stage == "train-bc":  # bc_with_nav_policy: the profile's algorithm on the mobile demos
        res = [train(lake, profile, t, algo, a.device, a.steps, "bc_with_nav_policy", "mimicgen_nav_demos")
               for t in a.tasks]
    elif a.stage == "train-one":
        res = [train(lake, profile, a.tasks[0], algo, a.device, a.steps, color_jitter=a.color_jitter)]
    elif a.stage == "train":  # every task at once on the one device, one process each
        fwd = ["--profile", a.profile, "--device", a.device]
        for flag, v in (("--steps", a.steps), ("--demos", a.demos), ("--size", a.size), ("--name", a.name),
                        ("--color-jitter", a.color_jitter)):
            if v is not None:
                fwd += [flag, str(v)]
        procs = [subprocess.Popen([sys.executable, __file__, *fwd, "--tasks", t, "--algo", algo, "--stage", "train-one",
                                   "--out", str(out / f"train_{t}")]) for t in a.tasks]
        codes = [p.wait() for p in procs]
        res = [json.loads((out / f"train_{t}" / "train-one.json").read_text())[0] for t, c in zip(a.tasks, codes) if c == 0]
        if any(codes):
            print(f"training exit codes {codes}", file=sys.stderr)
    else:
        res = [evaluate_task(lake, profile, t, algo, a.workers, a.eval_device, out) for t in a.tasks]
    (out / f"{a.stage}.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
