"""The faucet policy at its training pose, per episode: success, the handle's largest |normalised| turn, and the
gripper's path in the sink's frame (local x range and lowest height while near the handle; the expert
contacts at local x +0.06, pushes to -0.09, at y -0.095, z counter + 0.26; all relative to the faucet's side offset).

    python faucet_trace.py CHECKPOINT test-2,test-1 EPISODES [FIRST_SEED]
"""
import sys
import numpy as np
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
from mobipi_pipeline.policies.checkpoint import load_policy
from mobipi_pipeline.policies.runner import PolicyRunner
from mobipi_pipeline.sim.observations import robot_observation
ckpt, task = sys.argv[1], "turn_on_faucet"
policy = load_policy(ckpt, task=task, device="cpu")
size = int(policy.meta.get("camera_size", policy.cfg.encoder.image_size))
for key in sys.argv[2].split(","):
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, task, camera_names=(), use_camera_obs=False, camera_size=size)
    f = spec.fixture(spec.targets[task]); j = f.joint("handle")
    for e in range(int(sys.argv[3])):
        seed = (int(sys.argv[4]) if len(sys.argv) > 4 else 100) + e
        env.reset_episode(seed, base_pose=training_base_pose(spec, task))
        runner = PolicyRunner(policy, "cpu"); runner.reset(seed, env.episode_info)
        turn, path, ok = 0.0, [], False
        for t in range(500):
            obs = robot_observation(env, policy.cameras, size) if runner.needs_observation() else None
            env.step_policy_action(runner.act(obs))
            turn = max(turn, abs(j.normalised(env.fixture_state()[j.name])))
            eef = env.sim.data.site_xpos[env.robots[0].eef_site_id["right"]]
            d = eef[:2] - np.array([f.x, f.y]); c, s = np.cos(-f.yaw), np.sin(-f.yaw)
            path.append((c * d[0] - s * d[1], s * d[0] + c * d[1], eef[2]))
            if env._check_success():
                ok = True
                break
        P = np.array(path); low = P[P[:, 2] < P[:, 2].min() + 0.03]
        print(key, seed, "success" if ok else "FAIL", "steps", t + 1, "max turn %.3f" % turn,
              "lowest z %.3f" % P[:, 2].min(), "near the lowest: local x %.3f..%.3f y %.3f..%.3f" % (
                  low[:, 0].min(), low[:, 0].max(), low[:, 1].min(), low[:, 1].max()), flush=True)
    env.close()
