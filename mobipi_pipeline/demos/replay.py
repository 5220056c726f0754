"""Replay recorded actions from a demo's recorded initial state and report whether the task succeeds again."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.demos.dataset import Demo
from mobipi_pipeline.sim.scene_spec import SceneSpec


def replay_demo(demo: Demo, task: str) -> dict:
    """Rebuild the demo's env (its own scene spec and style), restore ``states[0]``, replay ``actions``."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    spec = SceneSpec.from_json(demo.attrs["spec_json"])
    env = KitchenTaskEnv(spec, task, camera_names=[], has_offscreen_renderer=False)
    try:
        env.reset_episode(int(demo.attrs["episode_seed"]))
        env.sim.set_state_from_flattened(demo.states[0])
        env.sim.forward()
        start_err = float(np.abs(env.sim.get_state().flatten() - demo.states[0]).max())
        success = False
        for a in demo.actions:
            env.step_arm(a)
        success = bool(env._check_success())
        final_state_err = float(np.abs(env.sim.get_state().flatten()[1:] - demo.states[-1][1:]).max()) if len(demo.states) else 0.0
        return {"demo": demo.name, "success": success, "start_state_error": start_err, "steps": len(demo.actions),
                "last_state_error": final_state_err}
    finally:
        env.close()
