"""The fused substep controllers (sim/fused_control.py) give robosuite's physics to the bit."""

import numpy as np

from mobipi_pipeline.sim.fused_control import FusedControl
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

CAMS = ["agentview_left"]


def _states(env, episodes):
    """Per episode: the simulator state after every step, and the last observation image."""
    out = []
    for seed, pose, actions in episodes:
        env.reset_episode(seed=seed, base_pose=pose)
        states = []
        for a in actions:
            obs, *_ = env.step_policy_action(a)
            states.append(env.sim.get_state().flatten())
        out.append((np.array(states), obs[f"{CAMS[0]}_image"]))
    return out


def test_fused_rollouts_equal_robosuite_ones_to_the_bit(scenes):
    spec = scenes("train-1")
    rng = np.random.default_rng(3)
    arm = rng.uniform(-1, 1, (12, 7))
    mobile = np.concatenate([rng.uniform(-1, 1, (6, 10)), np.zeros((6, 10))])  # base mode, then arm mode again
    mobile[6:, :7] = rng.uniform(-1, 1, (6, 7))
    episodes = [(1, None, arm), (2, None, mobile)]  # a reset between them builds new controllers
    fused = KitchenTaskEnv(spec, "close_drawer", camera_names=CAMS, camera_size=64)
    plain = KitchenTaskEnv(spec, "close_drawer", camera_names=CAMS, camera_size=64, fused_control=False)
    a, b = _states(fused, episodes), _states(plain, episodes)
    owner, control = fused._fused
    assert control is not None and owner is fused.robots[0].composite_controller
    # every substep but the goal-setting one of each step ran fused (the second episode's controller)
    assert control.substeps == len(mobile) * 24
    assert plain._fused[1] is None
    for (sa, ia), (sb, ib) in zip(a, b):
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(ia, ib)
    assert np.abs(a[0][0][-1] - a[0][0][0]).max() > 1e-3  # the arm moved: the comparison tested something
    fused.close()
    plain.close()


def test_configurations_it_does_not_reproduce_stay_robosuites(scenes):
    env = KitchenTaskEnv(scenes("train-0"), "close_door", camera_names=[], has_offscreen_renderer=False,
                         arm_controller_overrides={"interpolation": "linear", "ramp_ratio": 0.5})
    env.reset_episode(seed=0)
    assert FusedControl.for_robot(env.robots[0], env.sim) is None
    before = env.sim.data.qpos.copy()
    env.step_arm(np.array([0.5, 0, 0, 0, 0, 0, 0]))
    assert env._fused[1] is None and np.abs(env.sim.data.qpos - before).max() > 0
    env.close()
