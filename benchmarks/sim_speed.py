"""Simulation speed on one core: env build, reset, and steps/s with no camera, one 128^2 RGB camera, and both
base cameras as RGB-D + segmentation (fixture labels). Each row's limit is printed beside it: the raw physics
(``mujoco.mj_step`` for an env step's substeps, no controller, no robosuite) for the no-camera row, and the
no-camera row for the rows that render. Each interleaved on one env: the no-camera step against robosuite's
own (uncached) ``action_dim``; the step with the fused substep controllers against robosuite's controllers;
the two-camera observation step with frustum culling against the plain render. And the first env of a fresh
process, as every step process and rollout worker builds it, against robosuite's robot loading (which compiles
the robot alone first), in alternating processes.

    .venv/bin/python benchmarks/sim_speed.py [--scene train-0] [--task turn_on_stove] [--steps 200]

Pins itself to one CPU core and asks Mesa's llvmpipe for one render thread (LP_NUM_THREADS=1).
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="train-0")
    ap.add_argument("--task", default="turn_on_stove")
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import numpy as np

    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.layout import scene_for_key

    t = time.perf_counter()
    spec = scene_for_key(args.scene)
    t_spec = time.perf_counter() - t
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus visible, pinned to 1 core; "
          f"MUJOCO_GL={os.environ['MUJOCO_GL']}")
    print(f"scene {args.scene} spec generation: {t_spec * 1000:.1f} ms")
    rows = []
    for label, cams, per_step in (("no camera", [], False), ("1x 128^2 RGB", ["agentview_left"], False),
                                  ("2x 128^2 RGB-D + segmentation", [], True)):
        t = time.perf_counter()
        env = KitchenTaskEnv(spec, args.task, camera_names=cams, has_offscreen_renderer=True)
        build = time.perf_counter() - t
        env.reset_episode(0)
        resets = []
        for s in range(5):
            t = time.perf_counter()
            env.reset_episode(s)
            resets.append(time.perf_counter() - t)
        a = np.zeros(7)
        for _ in range(10):
            env.step_arm(a)
        t = time.perf_counter()
        for _ in range(args.steps):
            env.step_arm(a)
            if per_step:
                env.render_views(["agentview_left", "agentview_right"], size=128, depth=True, segmentation=True)
        sps = args.steps / (time.perf_counter() - t)
        rows.append((label, build, float(np.median(resets)), sps))
        env.close()
    raw = raw_physics_steps_per_second(spec, args.task, args.steps)
    action_dim_cache_gain(spec, args.task, args.steps)
    fused_control_gain(spec, args.task, args.steps)
    frustum_cull_gain(spec, args.task, args.steps)
    first_env_gain(args.scene, args.task)
    print(f"{'config':34s} {'build s':>8s} {'reset ms':>9s} {'steps/s':>8s}  limit: what it is measured against")
    for i, (label, build, reset, sps) in enumerate(rows):
        limit, what = (raw, "raw mj_step alone") if i == 0 else (rows[0][3], "the no-camera row")
        print(f"{label:34s} {build:8.2f} {reset * 1000:9.1f} {sps:8.1f}  {sps / limit:5.2f} of {limit:.1f} ({what})")


def interleaved(env, variants: dict, steps: int, block: int, actions=None) -> tuple[dict, int]:
    """Seconds of ``env.step_arm`` per variant, in alternating blocks of ``block`` steps (so a drift in the
    machine's speed falls on every variant alike). ``variants``: name -> a callable that switches the env to it.
    Returns the seconds per name and the steps each variant ran."""
    import numpy as np

    actions = np.zeros((block, 7)) if actions is None else actions
    spent = dict.fromkeys(variants, 0.0)
    blocks = max(1, steps // len(actions))
    for _ in range(blocks):
        for name, switch in variants.items():
            switch()
            t = time.perf_counter()
            for a in actions:
                env.step_arm(a)
            spent[name] += time.perf_counter() - t
    return spent, blocks * len(actions)


def action_dim_cache_gain(spec, task: str, steps: int, block: int = 20) -> None:
    """The no-camera step with the robot's cached ``action_dim`` (``kitchen_env.cache_action_dim``) against
    robosuite's own property on the same env, in alternating blocks of ``block`` steps (so a drift in the
    machine's speed falls on both alike)."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = KitchenTaskEnv(spec, task, camera_names=[], fused_control=False)  # the fused substeps never ask for it
    env.reset_episode(0)
    robot = env.robots[0]
    cached, original = type(robot), type(robot).__mro__[1]
    spent, n = interleaved(env, {cls: functools.partial(setattr, robot, "__class__", cls) for cls in (cached, original)},
                           steps, block)
    robot.__class__ = cached
    print(f"no camera, interleaved: cached action_dim {n / spent[cached]:.1f} steps/s, robosuite's property "
          f"{n / spent[original]:.1f} steps/s (x{spent[original] / spent[cached]:.2f})")
    env.close()


def fused_control_gain(spec, task: str, steps: int, block: int = 20) -> None:
    """The step with the fused substep controllers (``sim/fused_control.py``) against robosuite's own on the same
    env, in alternating blocks: without cameras (against raw MuJoCo's substeps, the limit of the controller
    work) and with the policy's two 128^2 RGB observations."""
    import numpy as np

    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (block, 7))
    for label, cams in (("no camera", []), ("2x 128^2 RGB observation step", ["agentview_left", "agentview_right"])):
        env = KitchenTaskEnv(spec, task, camera_names=cams)
        env.reset_episode(0)
        spent, n = interleaved(env, {f: functools.partial(setattr, env, "_fused_control", f) for f in (True, False)},
                               steps, block, actions)
        print(f"{label}, interleaved: fused controllers {n / spent[True]:.1f} steps/s, robosuite's "
              f"{n / spent[False]:.1f} steps/s (x{spent[False] / spent[True]:.2f}; the same physics to the bit: "
              f"tests/test_fused_control.py)")
        env.close()


_FIRST_ENV = r"""
import sys, time
from mobipi_pipeline.sim import kitchen_env as K
from mobipi_pipeline.sim.layout import scene_for_key
spec = scene_for_key(sys.argv[1])
t = time.perf_counter()
K.KitchenTaskEnv(spec, sys.argv[2], camera_names=["agentview_left"], compile_robot_alone=sys.argv[3] == "robosuite").close()
print(time.perf_counter() - t)
"""


def first_env_gain(scene: str, task: str, rounds: int = 5) -> None:
    """The first env of a fresh process (one camera) with the robot alone left uncompiled
    (``kitchen_env.robot_alone_not_compiled``) against robosuite's loading, which compiles it first: medians of
    ``rounds`` processes each, alternating (the imports are outside the timed build)."""
    import subprocess
    import sys

    import numpy as np

    spent = {"ours": [], "robosuite": []}
    for _ in range(rounds):
        for way in spent:
            run = subprocess.run([sys.executable, "-c", _FIRST_ENV, scene, task, way], capture_output=True, text=True,
                                 check=True)
            spent[way].append(float(run.stdout.split()[-1]))
    ours, theirs = float(np.median(spent["ours"])), float(np.median(spent["robosuite"]))
    print(f"first env of a process, {rounds} processes each, alternating: {ours:.2f} s, robosuite's robot loading "
          f"{theirs:.2f} s (x{theirs / ours:.2f}; the same compiled model to the byte: tests/test_kitchen_env.py)")


def frustum_cull_gain(spec, task: str, steps: int, block: int = 20) -> None:
    """The policy's observation step (both base cameras, 128^2 RGB, as the rollouts render them) with frustum
    culling (``sim/frustum_cull.py``) against robosuite's plain render on the same env, in alternating blocks;
    and one camera's render alone, each way."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = KitchenTaskEnv(spec, task, camera_names=["agentview_left", "agentview_right"])
    env.reset_episode(0)
    ctx = env.sim._render_context_offscreen
    renders = {"culled": ctx.render, "plain": functools.partial(type(ctx).render, ctx)}
    spent, n = interleaved(env, {k: functools.partial(setattr, ctx, "render", r) for k, r in renders.items()},
                           steps, block)
    blocks = n // block
    one = dict.fromkeys(renders, 0.0)
    cam = env.sim.model.camera_name2id("agentview_left")
    for _ in range(blocks):
        for name, render in renders.items():
            t = time.perf_counter()
            for _ in range(block):
                render(128, 128, camera_id=cam)
            one[name] += (time.perf_counter() - t) / n
    ctx.render = renders["culled"]
    print(f"2x 128^2 RGB observation step, interleaved: frustum-culled {n / spent['culled']:.1f} steps/s, plain "
          f"{n / spent['plain']:.1f} steps/s (x{spent['plain'] / spent['culled']:.2f}); one render "
          f"{one['culled'] * 1000:.2f} ms culled, {one['plain'] * 1000:.2f} ms plain (x{one['plain'] / one['culled']:.2f}; "
          f"the same images to the bit: tests/test_frustum_cull.py)")
    env.close()


def raw_physics_steps_per_second(spec, task: str, steps: int) -> float:
    """Env steps per second of MuJoCo alone: an env step's substeps of ``mujoco.mj_step`` on the same model and
    state, with the actuators held (no controller, no observation, no robosuite code)."""
    import mujoco
    import numpy as np

    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(0)
    model, data = env.sim.model._model, env.sim.data._data
    substeps = int(round(env.control_timestep / env.model_timestep))
    for _ in range(10 * substeps):
        mujoco.mj_step(model, data)
    t = time.perf_counter()
    for _ in range(steps * substeps):
        mujoco.mj_step(model, data)
    sps = steps / (time.perf_counter() - t)
    print(f"raw physics: {substeps} mj_step substeps per env step, {sps:.1f} env steps/s "
          f"({np.mean(model.opt.timestep) * 1000:.1f} ms timestep)")
    env.close()
    return sps


if __name__ == "__main__":
    main()
