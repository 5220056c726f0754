"""The faucet expert with the contact at faucet_side + SIDE and the sweep's end at faucet_side + END, 2 episodes
in each of train-0..4 and test-0..4; with MEAN the waypoints use that offset in every kitchen instead of the
kitchen's faucet_side (a policy that does not see the lever).

    python faucet_contact.py SIDE END [MEAN]
"""
import sys
from mobipi_pipeline.demos import scripted_expert as se
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
side, end = float(sys.argv[1]), float(sys.argv[2])
ignore = sys.argv[3] if len(sys.argv) > 3 else None
orig = se.task_waypoints
def patched(spec, task, state, info=None):
    w = orig(spec, task, state, info)
    f = spec.fixture(spec.targets[task]); fx = float(f.params.get("faucet_side", 0.0))
    base = fx if ignore is None else float(ignore)
    xs = [base + side, base + side, base + end, base + end]
    for p, x in zip(w, xs):
        p.local = (x, p.local[1])
    return w
se.task_waypoints = patched
tot = 0; n = 0
for key in "train-0 train-1 train-2 train-3 train-4 test-0 test-1 test-2 test-3 test-4".split():
    spec = load_scene(key)
    env = KitchenTaskEnv(spec, "turn_on_faucet", camera_names=(), use_camera_obs=False)
    f = spec.fixture(spec.targets["turn_on_faucet"]); j = f.joint("handle")
    out = []
    for s in range(2):
        env.reset_episode(10_000 + s, base_pose=training_base_pose(spec, "turn_on_faucet"))
        r = se.run_expert(env)
        out.append((r.success, r.steps, round(abs(j.normalised(env.fixture_state()[j.name])), 3)))
        tot += r.success; n += 1
    print(key, round(float(f.params.get("faucet_side", 0)), 3), out, flush=True)
    env.close()
print("total", tot, "/", n)
