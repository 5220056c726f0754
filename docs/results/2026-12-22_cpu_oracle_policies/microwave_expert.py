"""The scripted microwave expert at the training pose, 2 episodes in each of train-0..4 and test-0..4:
(success, steps) per episode.

    python microwave_expert.py
"""
from mobipi_pipeline.demos import scripted_expert as se
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
tot = n = 0
for key in "train-0 train-1 train-2 train-3 train-4 test-0 test-1 test-2 test-3 test-4".split():
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, "turn_on_microwave", camera_names=(), use_camera_obs=False)
    out = []
    for s in range(2):
        env.reset_episode(10_000 + s, base_pose=training_base_pose(spec, "turn_on_microwave"))
        r = se.run_expert(env)
        out.append((r.success, r.steps)); tot += r.success; n += 1
    print(key, out, flush=True)
    env.close()
print("total", tot, "/", n)
