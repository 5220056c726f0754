"""Roll a checkpoint out at the training pose; print the end effector (base frame) and the target's first joint
every 25 steps of a failed episode.

    python rollout_trace.py CHECKPOINT TASK test-0,test-1 EPISODES
"""
import sys, json, numpy as np
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
from mobipi_pipeline.policies.checkpoint import load_policy
from mobipi_pipeline.policies.runner import PolicyRunner
from mobipi_pipeline.sim.observations import robot_observation
ckpt, task = sys.argv[1], sys.argv[2]
policy = load_policy(ckpt, task=task, device="cpu")
size = int(policy.meta.get("camera_size", policy.cfg.encoder.image_size))
for key in sys.argv[3].split(","):
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, task, camera_names=(), use_camera_obs=False, camera_size=size)
    f = spec.fixture(spec.targets[task]); j = [jj for jj in f.joints][0]
    for seed in range(int(sys.argv[4])):
        env.reset_episode(1000 + seed, base_pose=training_base_pose(spec, task))
        runner = PolicyRunner(policy, "cpu"); runner.reset(1000 + seed, env.episode_info)
        q0 = env.fixture_state()[j.name]; trace = []; ok = False
        for t in range(500):
            obs = robot_observation(env, policy.cameras, size) if runner.needs_observation() else None
            if obs is None: obs_p = robot_observation(env, (), size)
            else: obs_p = obs
            env.step_policy_action(runner.act(obs))
            if t % 25 == 0: trace.append((t, *np.round(obs_p["robot0_eef_pos_base"], 3), round(env.fixture_state()[j.name], 3)))
            if env._check_success(): ok = True; break
        print(key, seed, "success" if ok else "FAIL", "steps", t + 1, "q0", round(q0, 3), "q_end", round(env.fixture_state()[j.name], 3), flush=True)
        if not ok:
            for r in trace: print("   ", r)
    env.close()
