"""The microwave policy at its training pose, per episode: success, when the button latched, the closest the
gripper came to the button (eef site to the button body), where it ended, the offset at the closest approach in
the microwave's frame, the button's deepest travel, and how many steps the policy opened the gripper.

    python microwave_trace.py CHECKPOINT test-1,test-2 EPISODES [FIRST_SEED]
"""
import sys
import numpy as np
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose, microwave_on
from mobipi_pipeline.policies.checkpoint import load_policy
from mobipi_pipeline.policies.runner import PolicyRunner
from mobipi_pipeline.sim.observations import robot_observation
ckpt, task = sys.argv[1], "turn_on_microwave"
policy = load_policy(ckpt, task=task, device="cpu")
size = int(policy.meta.get("camera_size", policy.cfg.encoder.image_size))
for key in sys.argv[2].split(","):
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, task, camera_names=(), use_camera_obs=False, camera_size=size)
    f = spec.fixture(spec.targets[task])
    for seed in range(int(sys.argv[3])):
        s0 = int(sys.argv[4]) if len(sys.argv) > 4 else 100
        env.reset_episode(s0 + seed, base_pose=training_base_pose(spec, task))
        runner = PolicyRunner(policy, "cpu"); runner.reset(s0 + seed, env.episode_info)
        latched, dmin, ok, best, travel = None, 9.0, False, None, 0.0
        bj = f.joint("button").name; grips = []
        for t in range(500):
            obs = robot_observation(env, policy.cameras, size) if runner.needs_observation() else None
            act = np.asarray(runner.act(obs)); grips.append(float(act[6])); env.step_policy_action(act)
            d = env.gripper_to_button()
            travel = max(travel, env.fixture_state()[bj])
            if d < dmin:
                dmin = d
                eef = env.sim.data.site_xpos[env.robots[0].eef_site_id["right"]]
                body = [mw for mw in env._microwaves if mw[0].name == f.name][0][3]
                off = eef - env.sim.data.body_xpos[body]; c, sn = np.cos(-f.yaw), np.sin(-f.yaw)
                best = (round(c * off[0] - sn * off[1], 3), round(sn * off[0] + c * off[1], 3), round(off[2], 3))
            if latched is None and microwave_on(f, env.fixture_state()): latched = t
            if env._check_success(): ok = True; break
        print(key, s0 + seed, "success" if ok else "FAIL", "steps", t + 1, "latched at", latched,
              "closest %.3f end %.3f" % (dmin, env.gripper_to_button()), "offset at closest (local x, y, z)", best, "max travel %.4f" % travel, "grip<0 (open) steps", int((np.array(grips) < 0).sum()), "of", len(grips), "first open at", next((i for i, g in enumerate(grips) if g < 0), None), flush=True)
    env.close()
