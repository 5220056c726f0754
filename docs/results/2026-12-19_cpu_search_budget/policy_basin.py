"""Where the arm policy itself succeeds around the training-relative pose: rollouts from the pose moved by fixed
yaw (and optionally forward / left) offsets, with the benchmark's episode seeds, the robot placed there
directly (no drive). It separates a placement method's misses from the policy's own narrow basin: if the
policy fails a few degrees off the pose, a search that lands there cannot do better.

    python benchmarks/policy_basin.py --checkpoint DIR --task close_door --scenes test-3 \
        [--yaw-deg -6 -4 -2 0 2 4 6] [--shift-cm 0] [--seeds 2] [--episodes 2] [--workers 2] --out FILE.md

Seeds are the mobile evaluation's (``evaluation_seeds``: seed s, episode e -> s * 1000 + e), so each offset
sees the same object states as the benchmark's episodes. Writes a markdown table (successes per offset and
scene) and prints it.

    python benchmarks/policy_basin.py --checkpoint DIR --task close_door --replay RECORDS.parquet --out FILE.md

``--replay``: for each episode of an evaluation (a lake's ``evaluation_runs`` or ``benchmark_report`` records), the policy placed directly at the pose the drive
reached and at the chosen pose, with that episode's seed, beside the episode's own outcome: whether a failure
is the drive's or the policy's at that pose.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from harness import fail, scenes_or_exit


def main(argv=None):
    from mobipi_pipeline.benchmark.evaluation import evaluation_seeds
    from mobipi_pipeline.evaluation.rollout import evaluate
    from mobipi_pipeline.sim.geometry import local_to_world_xy
    from mobipi_pipeline.sim.tasks import training_base_pose

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, required=True, help="the arm policy's checkpoint folder")
    ap.add_argument("--task", required=True)
    ap.add_argument("--scenes", nargs="+", help="the scenes of the offset table (not with --replay)")
    ap.add_argument("--replay", type=Path, help="an evaluation's records.parquet: replay its episodes' poses")
    ap.add_argument("--yaw-deg", type=float, nargs="+", default=[-6, -4, -2, 0, 2, 4, 6])
    ap.add_argument("--shift-cm", type=float, nargs="+", default=[0.0],
                    help="forward and left shifts (each one of these, both axes; 0 = yaw only)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=2, help="episode seeds per evaluation seed")
    ap.add_argument("--horizon", type=int, default=500, help="step limit of an episode")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if not (a.checkpoint / "policy.json").is_file():
        fail(f"--checkpoint: {a.checkpoint} holds no policy.json")
    for flag, v in (("--seeds", a.seeds), ("--episodes", a.episodes), ("--horizon", a.horizon),
                    ("--workers", a.workers)):
        if v < 1:
            fail(f"{flag}: must be at least 1, got {v}")
    if a.replay is not None:
        return replay(a)
    if not a.scenes:
        fail("--scenes: name at least one scene (or give --replay)")
    specs = scenes_or_exit(a.scenes)
    offsets = sorted({(0.0, 0.0, y) for y in a.yaw_deg}
                     | {(s, 0.0, 0.0) for s in a.shift_cm if s} | {(0.0, s, 0.0) for s in a.shift_cm if s})
    t0 = time.perf_counter()
    table = {}
    for key, spec in zip(a.scenes, specs):
        pose = training_base_pose(spec, a.task)
        seeds = [s * 1000 + e for s in evaluation_seeds(a.task, key, a.seeds) for e in range(a.episodes)]
        poses, ep_seeds, labels = [], [], []
        for fwd, left, yaw in offsets:
            xy = local_to_world_xy(pose[:2], pose[2], [fwd / 100, left / 100])
            for s in seeds:
                poses.append([xy[0], xy[1], pose[2] + np.radians(yaw)])
                ep_seeds.append(s)
                labels.append((fwd, left, yaw))
        recs = evaluate(a.checkpoint, a.task, spec, np.asarray(poses), ep_seeds, workers=a.workers,
                        max_steps=a.horizon, progress=True)
        for lab, r in zip(labels, recs):
            table.setdefault(lab, {}).setdefault(key, []).append(bool(r["success"]))
        print(f"{key}: {len(recs)} episodes, {time.perf_counter() - t0:.0f} s so far", flush=True)
    head = ["forward cm", "left cm", "yaw deg"] + a.scenes + ["all"]
    lines = [f"{a.task}: the policy placed at the training-relative pose + offset (no drive), episode seeds "
             f"{a.seeds} x {a.episodes} per scene, step limit {a.horizon}; {time.perf_counter() - t0:.0f} s", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for lab in offsets:
        cells = [f"{sum(table[lab][k])}/{len(table[lab][k])}" for k in a.scenes]
        ok = sum(sum(v) for v in table[lab].values())
        n = sum(len(v) for v in table[lab].values())
        lines.append("| " + " | ".join([f"{lab[0]:+.0f}", f"{lab[1]:+.0f}", f"{lab[2]:+.0f}"] + cells
                                       + [f"{ok}/{n}"]) + " |")
    write_md(a.out, "\n".join(lines) + "\n")


def replay(a):
    """``--replay``: each benchmark episode's reached and chosen poses, the policy placed there directly."""
    import pandas as pd

    from mobipi_pipeline.evaluation.rollout import evaluate

    if not a.replay.is_file():
        fail(f"--replay: {a.replay} is not a file")
    d = pd.read_parquet(a.replay)
    need = {"scene", "seed", "success", "method", "base_x", "base_y", "base_yaw", "reached_x", "reached_y",
            "reached_yaw"}
    if not need <= set(d.columns):
        fail(f"--replay: {a.replay} lacks the columns {sorted(need - set(d.columns))}")
    if set(d["task"]) != {a.task}:
        fail(f"--replay: {a.replay} holds {sorted(set(d['task']))} episodes, not {a.task!r}")
    t0 = time.perf_counter()
    lines = ["| scene | method | seed | episode (drive) | placed at the reached pose | placed at the chosen pose |",
             "|---|---|---|---|---|---|"]
    counts = np.zeros(3, int)
    for scene, g in d.groupby("scene", sort=False):
        reached = g[["reached_x", "reached_y", "reached_yaw"]].to_numpy(float)
        chosen = g[["base_x", "base_y", "base_yaw"]].to_numpy(float)
        seeds = g["seed"].to_numpy()
        recs = evaluate(a.checkpoint, a.task, scene, np.concatenate([reached, chosen]),
                        np.concatenate([seeds, seeds]), workers=a.workers, max_steps=a.horizon, progress=True)
        n = len(g)
        for i, (_, r) in enumerate(g.iterrows()):
            row = [bool(r["success"]), bool(recs[i]["success"]), bool(recs[n + i]["success"])]
            counts += row
            lines.append(f"| {scene} | {r['method']} | {r['seed']} | " + " | ".join("yes" if v else "no" for v in row)
                         + " |")
        print(f"{scene}: {2 * n} episodes, {time.perf_counter() - t0:.0f} s so far", flush=True)
    lines.append(f"| all | | | {counts[0]}/{len(d)} | {counts[1]}/{len(d)} | {counts[2]}/{len(d)} |")
    head = (f"{a.task}: the episodes of {a.replay}, the policy placed directly (no drive) at each one's reached "
            f"and chosen pose with its seed, step limit {a.horizon}; {time.perf_counter() - t0:.0f} s")
    write_md(a.out, head + "\n\n" + "\n".join(lines) + "\n")


def write_md(path: Path, md: str) -> None:
    from mobipi_pipeline.io.data_lake import atomic_write_bytes

    atomic_write_bytes(path, md.encode())
    print(md)


if __name__ == "__main__":
    main()
