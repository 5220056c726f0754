"""Every task x canonical scene: builds, resets unsolved, is solved when its joints reach the goal state; the
training pose is collision-free (MuJoCo contacts) and the target is visible from the right camera."""

import numpy as np
import pytest

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.layout import CANONICAL_SCENES
from mobipi_pipeline.sim.tasks import TASKS, goal_state, training_base_pose


@pytest.mark.parametrize("scene_key", list(CANONICAL_SCENES))
def test_every_task_in_every_scene(scenes, scene_key):
    """One env a scene, switched from task to task (``set_task``: the same as an env built for the task, a test
    below checks), as the scene's artifacts use it."""
    spec = scenes(scene_key)
    env = KitchenTaskEnv(spec, next(iter(TASKS)), camera_names=[])
    try:
        for task in TASKS:
            env.set_task(task)
            env.reset_episode(seed=1)
            assert not env._check_success(), (scene_key, task)
            np.testing.assert_allclose(env.base_pose(), training_base_pose(spec, task), atol=1e-6)
            assert not env.base_pose_collides(env.base_pose()), (scene_key, task, env.robot_contacts())
            views = env.render_views(["agentview_right"], size=128, depth=True)
            v = views["agentview_right"]
            assert v.rgb.shape == (128, 128, 3) and v.rgb.dtype == np.uint8
            assert (v.labels == env.target_label()).sum() > 0, (scene_key, task)
            assert np.isfinite(v.depth).all() and v.depth.min() > 0.05
            env.set_fixture_state(goal_state(spec, task, env.episode_info))
            assert env._check_success(), (scene_key, task)
    finally:
        env.close()


def test_initial_states_are_seeded(scenes):
    spec = scenes("train-0")
    env = KitchenTaskEnv(spec, "close_drawer", camera_names=[])
    j = spec.fixture(spec.targets["close_drawer"]).joint("drawer")
    env.reset_episode(seed=5)
    a = env.fixture_state()[j.name]
    env.reset_episode(seed=5)
    assert env.fixture_state()[j.name] == a
    assert 0.9 <= j.normalised(a) <= 1.0
    env.reset_episode(seed=6)
    assert env.fixture_state()[j.name] != a
    env.close()


def test_teleport_and_collision_check(scenes):
    spec = scenes("test-1")
    env = KitchenTaskEnv(spec, "turn_on_stove", camera_names=[])
    env.reset_episode(0)
    pose = np.array([spec.width / 2, spec.depth / 2 - 0.3, 0.7])
    env.set_base_pose(pose)
    np.testing.assert_allclose(env.base_pose(), pose, atol=1e-9)
    assert not env.base_pose_collides(pose)
    stove = spec.fixture(spec.targets["turn_on_stove"])
    inside_counter = np.array([stove.x, stove.y, 0.0])  # base point on the counter front edge
    assert env.base_pose_collides(inside_counter)
    # the check restores the state it found
    np.testing.assert_allclose(env.base_pose(), pose, atol=1e-9)
    env.close()


def test_rendering_settings_and_images_upright(scenes):
    spec = scenes("train-2")
    env = KitchenTaskEnv(spec, "turn_on_faucet", camera_names=["agentview_left"])
    obs = env.reset_episode(0)
    m = env.sim.model._model
    assert m.vis.quality.offsamples == 0 and m.vis.quality.shadowsize == 0
    img = obs["agentview_left_image"]
    assert img.shape == (128, 128, 3)
    # right way up: the floor/counter (closer, lower) is at the bottom, so depth grows towards the top rows
    d = env.render_views(["agentview_left"], size=64)["agentview_left"].depth
    assert np.median(d[:8]) > np.median(d[-8:])
    np.testing.assert_array_equal(env.render_views(["agentview_left"], size=128, depth=False, segmentation=False)["agentview_left"].rgb, img)
    env.close()


def test_an_env_renders_the_same_after_another_env_comes_and_goes(scenes):
    """robosuite makes a GL context current only when it creates it: an env built (or closed) beside a live
    one used to leave the live one drawing into the wrong context (near-black images). Each env now makes its
    own context current before it renders, robosuite's camera observations included."""
    env = KitchenTaskEnv(scenes("train-0"), "turn_on_stove", camera_names=["agentview_left"])
    try:
        obs = env.reset_episode(0)
        before = env.render_views(["agentview_left", "agentview_right"], 96, depth=True, segmentation=True)
        other = KitchenTaskEnv(scenes("test-1"), "close_door", camera_names=[])
        other.reset_episode(0)
        theirs = other.render_views(["agentview_left"], 96, depth=False, segmentation=False)["agentview_left"].rgb
        mine = env.render_views(["agentview_left"], 96, depth=False, segmentation=False)["agentview_left"].rgb
        np.testing.assert_array_equal(mine, before["agentview_left"].rgb)
        assert np.abs(theirs.astype(int) - mine.astype(int)).mean() > 5  # two scenes, two different images
        other.close()
        del other
        import gc
        gc.collect()  # robosuite frees a GL context when its last reference goes
        after = env.render_views(["agentview_left", "agentview_right"], 96, depth=True, segmentation=True)
        for cam in before:
            np.testing.assert_array_equal(after[cam].rgb, before[cam].rgb)
            np.testing.assert_array_equal(after[cam].labels, before[cam].labels)
            np.testing.assert_allclose(after[cam].depth, before[cam].depth)
        np.testing.assert_array_equal(env.reset_episode(0)["agentview_left_image"], obs["agentview_left_image"])
    finally:
        env.close()


_TWO_FIRST_ENVS = r"""
import hashlib, json, os, sys, tempfile
import mujoco
from mobipi_pipeline.sim import kitchen_env as K
from mobipi_pipeline.sim.layout import scene_for_key

out = {}
for name, robot_alone in (("ours", False), ("robosuite", True)):  # robosuite's loading compiles the robot alone
    env = K.KitchenTaskEnv(scene_for_key("train-0"), "close_door", camera_names=[], has_offscreen_renderer=False,
                           compile_robot_alone=robot_alone)
    fd, path = tempfile.mkstemp(suffix=".mjb"); os.close(fd)
    mujoco.mj_saveModel(env.sim.model._model, path, None)
    digest = lambda b: hashlib.sha256(b).hexdigest()
    out[name] = {"robot_alone": env.robots[0].robot_model.mujoco_model is not None,
                 "model": digest(open(path, "rb").read()), "raw_xml": digest(env.sim.model.get_xml().encode()),
                 "model_xml": digest(env.model_xml().encode())}
    os.unlink(path)
    env.close()
print(json.dumps(out))
"""


def test_the_robot_alone_is_not_compiled_and_the_kitchen_compiles_the_same():
    """The env skips robosuite's compile of the robot alone (its full-detail visual meshes, ~1 s of a process's
    first env); the kitchen's compiled model is the same to the byte as robosuite's way gives, and its MJCF
    text the same whatever the process compiled before. A fresh process, so that the first env's compile reads
    every mesh itself."""
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _TWO_FIRST_ENVS], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    ours, theirs = got["ours"], got["robosuite"]
    assert not ours["robot_alone"] and theirs["robot_alone"]
    assert ours["model"] == theirs["model"]
    assert ours["raw_xml"] != theirs["raw_xml"]  # MuJoCo's text differs with its asset cache's state ...
    assert ours["model_xml"] == theirs["model_xml"]  # ... the env's does not


def test_bad_inputs(scenes):
    spec = scenes("train-0")
    with pytest.raises(InputError, match="unknown task 'fly'"):
        KitchenTaskEnv(spec, "fly")
    with pytest.raises(InputError, match="unknown camera 'roof'"):
        KitchenTaskEnv(spec, "close_door", camera_names=["roof"])
    env = KitchenTaskEnv(spec, "close_door", camera_names=[])
    env.reset_episode(0)
    with pytest.raises(InputError, match="7 entries"):
        env.step_arm(np.zeros(6))
    env.close()


def test_camera_rig_matches_mujoco(scenes):
    from mobipi_pipeline.sim.camera_rig import base_cameras_c2w

    spec = scenes("train-3")
    env = KitchenTaskEnv(spec, "close_door", camera_names=[], has_offscreen_renderer=False)
    env.reset_episode(0)
    pose = np.array([2.1, 1.7, -0.8])
    env.set_base_pose(pose)
    for cam in ("agentview_left", "agentview_right"):
        cid = env.sim.model.camera_name2id(cam)
        M = base_cameras_c2w(pose[None], cam)[0]
        np.testing.assert_allclose(M[:3, 3], env.sim.data.cam_xpos[cid], atol=1e-6)
        np.testing.assert_allclose(M[:3, :3], env.sim.data.cam_xmat[cid].reshape(3, 3), atol=1e-6)
    env.close()


def test_cached_action_dim_steps_exactly_as_robosuite(scenes):
    """The robot's cached action_dim (kitchen_env.cache_action_dim) follows each reset's new controller and
    leaves the physics bit for bit as robosuite's own property does."""
    env = KitchenTaskEnv(scenes("train-0"), "close_door", camera_names=[])
    robot = env.robots[0]
    cached_class, original_class = type(robot), type(robot).__mro__[1]
    assert cached_class is not original_class and cached_class.__name__ == original_class.__name__
    actions = np.random.default_rng(3).uniform(-0.5, 0.5, (12, 7))

    def trajectory():
        env.reset_episode(seed=2)
        assert robot.action_dim == original_class.action_dim.fget(robot) == env.action_dim
        out = []
        for a in actions:
            env.step_arm(a)
            out.append(env.sim.data.qpos.copy())
        return np.stack(out)

    with_cache = trajectory()
    robot.__class__ = original_class
    try:
        without = trajectory()
    finally:
        robot.__class__ = cached_class
    np.testing.assert_array_equal(with_cache, without)
    controller = robot.composite_controller
    env.reset_episode(seed=3)  # a new controller: the cache recomputes for it
    assert robot.composite_controller is not controller
    assert robot.action_dim == original_class.action_dim.fget(robot)
    env.close()


def test_set_task_resets_as_an_env_built_for_that_task(scenes):
    spec = scenes("train-1")
    env = KitchenTaskEnv(spec, "close_door", camera_names=[])
    env.reset_episode(seed=2)
    env.step_arm(np.full(7, 0.3))  # leave the first task's state behind
    env.set_task("turn_on_stove")
    fresh = KitchenTaskEnv(spec, "turn_on_stove", camera_names=[])
    for e in (env, fresh):
        e.reset_episode(seed=5)
    assert env.horizon == fresh.horizon and env.target_label() == fresh.target_label()
    np.testing.assert_array_equal(env.sim.get_state().flatten(), fresh.sim.get_state().flatten())
    np.testing.assert_array_equal(env.base_pose(), fresh.base_pose())
    a, b = (e.render_views(["agentview_right"], size=64)["agentview_right"] for e in (env, fresh))
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert env._check_success() == fresh._check_success()
    assert env.target_label() != KitchenTaskEnv(spec, "close_door", camera_names=[]).target_label()
    with pytest.raises(InputError):
        env.set_task("make_coffee")
    env.close()
    fresh.close()
