"""MimicGen-style generation throughput: successful demos per CPU-core-hour per task, with both base cameras
and the eye-in-hand camera rendered at 128^2 for every kept step.

    .venv/bin/python benchmarks/demo_throughput.py [--num 4] [--tasks close_door,...] [--scenes 2]

Runs one worker pinned to one core (LP_NUM_THREADS=1), so the rate is per core. Each task's limit is printed
beside it: the demos per core-hour if every attempt's steps cost only an env step with the three cameras
rendered (the kept demos' mean length x attempts per kept demo), without the expert, the re-targeting or the
writing.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num", type=int, default=4)
    ap.add_argument("--tasks", default="close_door,turn_on_faucet,turn_on_microwave,close_drawer,turn_on_stove")
    ap.add_argument("--scenes", type=int, default=2, help="training scenes used (train-0..)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from harness import env_step_seconds
    from mobipi_pipeline.demos.mimicgen import generate_demos
    from mobipi_pipeline.sim.layout import scene_for_key

    specs = [scene_for_key(f"train-{i}") for i in range(args.scenes)]
    cams = ["agentview_left", "agentview_right", "robot0_eye_in_hand"]

    def render3(env):  # what every kept step renders
        env.render_views(cams, size=128, depth=False, segmentation=False)

    print(f"{'task':20s} {'attempts':>8s} {'kept':>5s} {'rate':>6s} {'steps/demo':>10s} {'s/demo':>7s} {'demos/core-h':>12s}"
          f" {'limit':>7s} {'ratio':>5s}")
    for task in args.tasks.split(","):
        t = time.perf_counter()
        rep = generate_demos(task, specs, args.num, seed=args.seed, workers=1, progress=False)
        dt = time.perf_counter() - t
        steps = sum(len(e.actions) for e in rep.episodes) / max(len(rep.episodes), 1)
        rate = rep.successes / (dt / 3600)
        limit = 3600 / (steps * rep.attempts / max(rep.successes, 1) * env_step_seconds(specs[0], task, render3))
        print(f"{task:20s} {rep.attempts:8d} {rep.successes:5d} {rep.success_rate:6.0%} {steps:10.0f} "
              f"{dt / max(rep.successes, 1):7.1f} {rate:12.0f} {limit:7.0f} {rate / limit:5.2f}", flush=True)


if __name__ == "__main__":
    main()
