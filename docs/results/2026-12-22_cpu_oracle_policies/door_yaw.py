"""The close_door expert with its gripper turned YAW radians about the vertical (0: as before the quarter turn),
2 episodes in each of SCENES at the training pose: (success, steps, the door's final angle).

    python door_yaw.py YAW train-0,train-1,...,test-4
"""
import sys, numpy as np
from mobipi_pipeline.demos import scripted_expert as se
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
yaw = float(sys.argv[1])  # radians; 0 = the old expert
orig = se.task_waypoints
def patched(spec, task, state, info=None):
    w = orig(spec, task, state, info)
    for p in w: p.yaw = yaw
    return w
se.task_waypoints = patched
tot = n = 0
for key in sys.argv[2].split(","):
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, "close_door", camera_names=(), use_camera_obs=False)
    j = spec.fixture(spec.targets["close_door"]).joint("door")
    bp = training_base_pose(spec, "close_door")
    out = []
    for s in range(2):
        env.reset_episode(10_000 + s, base_pose=bp)
        r = se.run_expert(env)
        out.append((r.success, r.steps, round(env.fixture_state()[j.name], 2)))
        tot += r.success; n += 1
    print(key, out, flush=True)
    env.close()
print("total", tot, n)
