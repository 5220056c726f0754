"""The scripted drawer expert with its push point moved: 3 episodes in each listed kitchen, printing
(success, steps, the drawer's final opening in m).

    python drawer_push_point.py INSET|centre train-0,train-1,...

INSET: metres in from the drawer's edge on the robot's side (the product's DRAWER_PUSH_INSET is 0.12);
centre: the drawer's centre, the expert's push point before 2026-12-22.
"""
import sys
from mobipi_pipeline.demos import scripted_expert as se
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
orig = se.task_waypoints
inset = None if sys.argv[1] == "centre" else float(sys.argv[1])
def patched(spec, task, state, info=None):
    w = orig(spec, task, state, info)
    f = spec.fixture(spec.targets[task])
    for p in w:
        p.local = (0.0 if inset is None else -f.width / 2 + inset, p.local[1])
    return w
se.task_waypoints = patched
keys = sys.argv[2].split(",")
for key in keys:
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, "close_drawer", camera_names=(), use_camera_obs=False)
    j = spec.fixture(spec.targets["close_drawer"]).joints[0].name
    out = []
    for s in range(3):
        env.reset_episode(10_000 + s, base_pose=training_base_pose(spec, "close_drawer"))
        r = se.run_expert(env)
        out.append((r.success, r.steps, round(env.fixture_state()[j], 4)))
    print(inset, key, out, flush=True)
    env.close()
