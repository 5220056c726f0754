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
    # the base held still while the arm worked
    np.testing.assert_allclose(env.base_pose()[:2], base0[:2], atol=0.01)
    env.close()
