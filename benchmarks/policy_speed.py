"""Policy speed: training steps/s (CPU and, if present, GPU), inference latency per action chunk (BeT;
Diffusion with DDPM-100 and DDIM-10) and closed-loop rollout steps/s per worker with the policy in the loop.

    .venv/bin/python benchmarks/policy_speed.py [--size small] [--train-steps 30] [--rollout-steps 100]

Training speed depends only on shapes, so it runs on a synthetic in-memory dataset (2,000 frames of 128^2
images, random actions); the rollout uses an untrained checkpoint of the same size (its speed does not depend
on the weights). CPU figures use one torch thread unless --threads says otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def synthetic_data(n: int = 2000, size: int = 128, task: str = "close_drawer"):
    import numpy as np

    from mobipi_pipeline.policies.data import TrainingData

    rng = np.random.default_rng(0)
    imgs = {c: rng.integers(0, 255, (n, size, size, 3), dtype=np.uint8) for c in ("agentview_left", "agentview_right")}
    starts = np.arange(0, n, 200)
    return TrainingData(task=task, images=imgs, lowdim=rng.normal(size=(n, 15)).astype(np.float32),
                        actions=rng.uniform(-1, 1, (n, 7)).astype(np.float32), starts=starts,
                        ends=np.minimum(starts + 200, n), demo_names=[f"demo_{i}" for i in range(len(starts))],
                        source="synthetic")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="small", help="policy size preset (tiny, small, paper)")
    ap.add_argument("--train-steps", type=int, default=30)
    ap.add_argument("--rollout-steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--skip-cpu-train", action="store_true")
    a = ap.parse_args()
    import numpy as np
    import torch

    from mobipi_pipeline.policies.checkpoint import save_policy
    from mobipi_pipeline.policies.config import preset, with_steps
    from mobipi_pipeline.policies.runner import PolicyRunner
    from mobipi_pipeline.policies.train import train_policy

    torch.set_num_threads(a.threads)
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, torch threads {a.threads}, "
          f"GPU: {gpu or 'none'}; size preset {a.size}")
    data = synthetic_data()
    devices = ([] if a.skip_cpu_train else ["cpu"]) + (["cuda"] if gpu else [])
    print("\ntraining (batch from the preset, synthetic 128^2 data):")
    for algo in ("bet", "diffusion"):
        cfg = with_steps(preset(algo, a.size), a.train_steps)
        for dev in devices:
            warm = with_steps(cfg, 3)
            train_policy(warm, data, device=dev, progress=False)
            r = train_policy(cfg, data, device=dev, progress=False)
            print(f"  {algo:9s} {dev:4s}: {r.steps_per_second:8.2f} steps/s (batch {cfg.train.batch_size})")
    print("\ninference latency per action chunk (batch 1; encode the new frame + predict):")
    ckpts = {}
    tmp = tempfile.mkdtemp()
    for algo, inference in (("bet", None), ("diffusion", "ddpm"), ("diffusion", "ddim")):
        cfg = preset(algo, a.size)
        if inference:
            cfg = dataclasses.replace(cfg, inference=inference)
        pol = train_policy(with_steps(cfg, 1), data, device="cpu", progress=False).policy
        label = algo if not inference else f"{algo}-{inference.upper()}{100 if inference == 'ddpm' else cfg.inference_steps}"
        if inference != "ddpm":
            ckpts[label] = save_policy(pol, os.path.join(tmp, label), extra={"camera_size": 128})
        for dev in ["cpu"] + (["cuda"] if gpu else []):
            p = pol.to(dev).eval()
            obs = {"agentview_left_image": data.images["agentview_left"][0],
                   "agentview_right_image": data.images["agentview_right"][0],
                   "robot0_eef_pos_base": np.zeros(3, np.float32), "robot0_eef_quat_base": np.array([0, 0, 0, 1.0], np.float32),
                   "robot0_gripper_qpos": np.zeros(2, np.float32)}
            runner = PolicyRunner(p, dev)
            times = []
            for i in range(12 if dev == "cpu" else 30):
                runner.reset(i)
                if dev == "cuda":
                    torch.cuda.synchronize()
                t = time.perf_counter()
                runner.act(obs)
                if dev == "cuda":
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t)
            ms = 1000 * float(np.median(times[2:]))
            print(f"  {label:15s} {dev:4s}: {ms:8.2f} ms per chunk of {p.n_action_steps} executed actions")
    print(f"\nrollout, one worker, {a.rollout_steps} steps per episode, policy on CPU (1 thread):")
    from mobipi_pipeline.evaluation.rollout import evaluate
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.sim.tasks import training_base_pose

    spec = load_scene("train-0")
    pose = training_base_pose(spec, "close_drawer")
    from harness import env_step_seconds
    from mobipi_pipeline.sim.observations import robot_observation

    # the rollout's observation (``robot_observation`` of both base cameras at 128^2, as ``evaluation.rollout``
    # takes it), zero actions from the same pose
    cams = ("agentview_left", "agentview_right")
    limit = 1.0 / env_step_seconds(spec, "close_drawer", lambda env: robot_observation(env, cams, 128),
                                   a.rollout_steps, pose=pose)
    print(f"  limit: the env alone, the same two 128^2 cameras observed, zero actions: {limit:.1f} env steps/s")
    for label, path in ckpts.items():
        evaluate(path, "close_drawer", spec, [pose], [0], workers=1, max_steps=5, progress=False)  # build + warm
        t = time.perf_counter()
        recs = evaluate(path, "close_drawer", spec, [pose, pose], [1, 2], workers=1, max_steps=a.rollout_steps,
                        progress=False)
        steps = sum(r["steps"] for r in recs)
        sps = steps / (time.perf_counter() - t)
        print(f"  {label:15s}: {sps:8.1f} env steps/s (2 cameras at 128^2 for each frame a plan reads: every step "
              f"for BeT, obs_horizon of every n_action_steps for Diffusion), {sps / limit:.2f} of the limit")


if __name__ == "__main__":
    main()
