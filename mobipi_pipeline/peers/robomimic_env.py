"""The kitchen task as robomimic 0.3.0 builds a robosuite environment from a dataset's env metadata.

robomimic's ``EnvUtils.create_env_from_metadata`` calls ``robosuite.make(env_meta["env_name"],
**env_meta["env_kwargs"], has_renderer=..., has_offscreen_renderer=..., ignore_done=True, use_object_obs=True,
use_camera_obs=..., camera_depths=False)`` and then reads observations through robosuite's
``_get_observations``, steps with the policy's action and scores ``_check_success``. ``MobipiKitchen`` is
``KitchenTaskEnv`` in that shape (robosuite registers every environment class by its name, so importing this
module is what makes ``robosuite.make("MobipiKitchen", ...)`` work):

- its keyword arguments are the ones a demo file's ``env_args`` holds (``demos/dataset.py``): the scene by its
  key (the training scene as the registry has it; or a scene spec's dict, such as a demo's own ``spec_json``,
  whose style the demos' generator varies), the task, the cameras and their size, and the flags robomimic adds;
- observations are the demos' own (``sim/observations.py``: the camera images, the end effector in the base
  frame, the gripper), plus the ``object-state`` vector robomimic requires (the fixtures' joint values). Images
  are handed over bottom row first: robomimic 0.3.0 flips every image it gets (robosuite's OpenGL convention
  before 1.5), which turns them back into the demos' right-way-up images;
- a 7-D action is the demos' (arm delta + gripper, the base still), a 10-D one the mobile demos' (+ the base);
  its ``action_spec`` is the 7-D one (robomimic's frame-stack wrapper records a zero action of that size at a
  reset, beside the 7-D actions a policy then takes);
- each reset starts the next episode seed (0, 1, 2, ...), so a run's rollouts differ and repeat run to run.
"""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.sim.kitchen_env import MOBILE_ACTION_DIM, KitchenTaskEnv
from mobipi_pipeline.sim.observations import object_state, robot_observation


class MobipiKitchen(KitchenTaskEnv):
    def __init__(self, scene: str | dict, task: str, camera_names=("agentview_left", "agentview_right"),
                 camera_size: int = 128, use_camera_obs: bool = True, has_renderer: bool = False,
                 has_offscreen_renderer: bool = True, ignore_done: bool = True, use_object_obs: bool = True,
                 camera_depths: bool = False, render_gpu_device_id: int = -1, seed: int = 0):
        from mobipi_pipeline.scene_registry import load_scene
        from mobipi_pipeline.sim.scene_spec import SceneSpec

        if has_renderer:
            raise ValueError("MobipiKitchen renders off screen only (has_renderer=False)")
        self._obs_cameras = list(camera_names) if use_camera_obs else []
        self._obs_size = int(camera_size)
        self._next_episode = 0
        # built as the demos' generator builds its env (no robosuite camera observables: the demos' observations
        # are rendered here, by sim/observations.py)
        spec = SceneSpec.from_dict(scene) if isinstance(scene, dict) else load_scene(scene)
        super().__init__(spec, task, camera_names=[], camera_size=camera_size,
                         has_offscreen_renderer=True, seed=seed)

    def reset(self):
        self._episode_seed = self._next_episode
        self._next_episode += 1
        self._requested_pose = None  # (the task's training pose: where the demos start)
        return super().reset()

    def _get_observations(self, force_update: bool = False):
        obs = robot_observation(self, self._obs_cameras, self._obs_size)
        for c in self._obs_cameras:
            obs[f"{c}_image"] = np.ascontiguousarray(obs[f"{c}_image"][::-1])
        obs["object-state"] = object_state(self)
        return obs

    @property
    def action_spec(self):
        return -np.ones(7), np.ones(7)

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(-1)
        if len(a) == 7:
            a = self.arm_action(a)
        elif len(a) == MOBILE_ACTION_DIM:
            a = self.mobile_action(a)
        return super().step(a)
