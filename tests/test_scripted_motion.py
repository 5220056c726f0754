"""A short scripted arm motion from the training pose operates each task's fixture through physics."""

import numpy as np
import pytest

from mobipi_pipeline.demos.scripted_expert import run_expert
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import TASKS

SCENE_FOR_TASK = dict(zip(TASKS, ["train-0", "train-1", "train-2", "train-3", "train-4"]))


@pytest.mark.parametrize("task", list(TASKS))
def test_scripted_motion_operates_fixture(scenes, task):
    spec = scenes(SCENE_FOR_TASK[task])
    env = KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(seed=0)
    before = env.fixture_state()
    base0 = env.base_pose()
    assert not env._check_success()
    result = run_expert(env)
    after = env.fixture_state()
    assert result.success, (task, {k: (before[k], after[k]) for k in after if abs(after[k] - before[k]) > 1e-3})
    assert result.actions.shape[1] == 7 and np.abs(result.actions).max() <= 1.0
    assert result.steps <= env.horizon
    target = spec.fixture(spec.targets[task])
    moved = [j.name for j in target.joints if abs(after[j.name] - before[j.name]) > 0.01]
    assert moved, f"{task}: no joint of {target.name} moved"
    # the base held still while the arm worked. close_door's sweep presses the shut door on to 0.3 rad past its
    # stop, and with the gripper turned a quarter turn (DOOR_YAW) the base gives 1.5-1.8 cm there (0.6-0.8 cm
    # unturned; a sweep that ends at the stop: 0.9 cm, measured over train-0, train-2, test-4)
    np.testing.assert_allclose(env.base_pose()[:2], base0[:2], atol=0.02 if task == "close_door" else 0.01)
    env.close()


def test_the_drawer_is_pushed_to_its_stop_in_the_widest_kitchen(scenes):
    """The drawer expert pushes near the drawer's edge on the robot's side, so its reach does not grow with the
    drawer's width: in the widest of the ten kitchens' drawers (train-2, 0.595 m), where a push at the centre ran
    out of reach 1.5-1.9 cm before the stop, it closes the drawer to the stop, not just past the threshold."""
    from mobipi_pipeline.sim.tasks import CLOSED_THRESHOLD

    spec = scenes("train-2")
    drawer = spec.fixture(spec.targets["close_drawer"])
    assert drawer.width > 0.59
    env = KitchenTaskEnv(spec, "close_drawer", camera_names=[])
    joint = drawer.joint("drawer")
    for seed in (0, 1):
        env.reset_episode(seed=seed)
        assert joint.normalised(env.fixture_state()[joint.name]) > 0.85
        assert run_expert(env).success
        assert joint.normalised(env.fixture_state()[joint.name]) < CLOSED_THRESHOLD / 5
    env.close()


def test_one_faucet_push_turns_the_lever_wherever_the_layouts_put_it(scenes):
    """The faucet expert comes down 11 cm beside the lever: the waypoints made for a lever at the sink's centre
    turn the handle with the lever at either end of the layouts' range (faucet_side -0.06..+0.06 m), so a policy
    that does not follow the lever's offset still turns it (at 6 cm beside it, such a push missed the lever at
    +0.04)."""
    from mobipi_pipeline.demos.scripted_expert import task_waypoints
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    task = "turn_on_faucet"
    base = scenes("train-1")

    def with_side(side):
        d = base.to_dict()
        for f in d["fixtures"]:
            if f["name"] == base.targets[task]:
                f["params"]["faucet_side"] = side
        return SceneSpec.from_dict(d)

    for side in (-0.06, 0.06):
        env = KitchenTaskEnv(with_side(side), task, camera_names=[])
        env.reset_episode(seed=0)
        centred = task_waypoints(with_side(0.0), task, env.fixture_state(), env.episode_info)
        handle = env.scene.fixture(env.scene.targets[task]).joint("handle")
        result = run_expert(env, waypoints=centred)
        assert result.success, (side, handle.normalised(env.fixture_state()[handle.name]))
        env.close()


def test_the_gripper_comes_down_between_the_open_door_and_a_wall(scenes):
    """test-4 puts the microwave's hinge 17 cm from the west wall, the gap the close_door expert must come down in
    beside the open door. Turned a quarter turn, the gripper reaches the contact height there and sweeps the door
    shut in as many steps as elsewhere; with its wide side across the gap it lodged 11 cm above that height on the
    wall and the door's top edge and needed 403-441 steps."""
    from mobipi_pipeline.demos.scripted_expert import task_waypoints, waypoint_world

    spec = scenes("test-4")
    task = "close_door"
    f = spec.fixture(spec.targets[task])
    assert f.x - f.width / 2 < 0.2, "test-4's microwave no longer sits beside the wall: pick the kitchen that does"
    env = KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(seed=1)
    contact = next(w for w in task_waypoints(spec, task, env.fixture_state(), env.episode_info) if w.segment == "contact")
    lowest = []

    def record(e, a):
        lowest.append(float(e.sim.data.site_xpos[e.robots[0].eef_site_id["right"]][2]))

    result = run_expert(env, on_step=record)
    env.close()
    contact_z = waypoint_world(spec, task, contact)[2]
    sweep_start = result.segments.index("interact")
    assert min(lowest[:sweep_start]) < contact_z + 0.015, (min(lowest[:sweep_start]), contact_z)
    assert result.success and result.steps < 320, (result.success, result.steps)
