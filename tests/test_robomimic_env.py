"""robomimic's way into the kitchens: a demo file's env metadata builds the task through ``robosuite.make`` (as
robomimic's ``EnvUtils.create_env_from_metadata`` does), and robomimic's own train script, run in its own
environment, evaluates its policy there with rollouts on."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mobipi_pipeline.demos.dataset import DemoDataset, write_dataset
from mobipi_pipeline.demos.mimicgen import generate_demos

ROOT = Path(__file__).resolve().parents[1]
PEER = ROOT / ".peers" / "robomimic" / "bin" / "python"
SIZE = 48
# the flags robomimic 0.3.0's EnvRobosuite adds to env_kwargs (render off, images on)
ROBOMIMIC_FLAGS = dict(has_renderer=False, has_offscreen_renderer=True, ignore_done=True, use_object_obs=True,
                       use_camera_obs=True, camera_depths=False)


@pytest.fixture(scope="module")
def demos(scenes, tmp_path_factory):
    rep = generate_demos("close_door", [scenes("train-0")], num=1, seed=5, camera_size=SIZE, progress=False,
                         num_sources=1)
    return write_dataset(tmp_path_factory.mktemp("robomimic") / "demos.hdf5", "close_door", rep.episodes,
                         camera_size=SIZE)


def test_the_env_metadata_builds_the_kitchen_a_demo_replays_to_success_in(demos):
    """robosuite.make on the file's env metadata (the scene as the demo's own spec): the demo's first observation
    (images as robomimic flips them back), its actions replayed to the task's own success check."""
    import robosuite

    import mobipi_pipeline.peers.robomimic_env  # noqa: F401  (what robomimic's launcher imports)

    with DemoDataset(demos) as ds:
        meta = ds.env_args
        g = ds.data["demo_0"]
        first = {k: g["obs"][k][0] for k in g["obs"]}
        actions = g["actions"][()]
        seed = int(g.attrs["episode_seed"])
        spec = json.loads(g.attrs["spec_json"])  # (the generator varies each demo's style: its own colours)
    assert (meta["type"], meta["env_name"]) == (1, "MobipiKitchen")  # robomimic's EnvType.ROBOSUITE_TYPE
    assert meta["env_kwargs"] == {"scene": "train-0", "task": "close_door", "camera_size": SIZE,
                                  "camera_names": ["agentview_left", "agentview_right", "robot0_eye_in_hand"]}
    env = robosuite.make(meta["env_name"], **{**meta["env_kwargs"], "scene": spec}, **ROBOMIMIC_FLAGS)
    try:
        env._next_episode = seed  # (a rollout's resets count 0, 1, 2, ...; the demo's episode here)
        obs = env.reset()
        assert set(first) <= set(obs) and obs["object-state"].ndim == 1
        for k, v in first.items():
            got = obs[k][::-1] if k.endswith("_image") else obs[k]
            np.testing.assert_allclose(got, v, atol=1e-5, err_msg=k)
        assert not env._check_success()
        for a in actions:
            env.step(a)
        assert env._check_success()
    finally:
        env.close()


@pytest.mark.skipif(not PEER.exists(), reason="robomimic's environment is not built (./scripts/setup.sh --peers)")
def test_robomimics_train_script_runs_its_rollouts_in_a_kitchen_and_its_exit_status_says_so(demos, tmp_path):
    cfg = {"algo_name": "bc",
           "experiment": {"name": "kitchen", "validate": False, "epoch_every_n_steps": 3, "render_video": False,
                          "save": {"enabled": False}, "logging": {"terminal_output_to_txt": False, "log_tb": False},
                          "rollout": {"enabled": True, "n": 1, "horizon": 12, "rate": 1, "warmstart": 0}},
           "train": {"data": str(demos), "output_dir": str(tmp_path / "out"), "num_epochs": 1, "batch_size": 4,
                     "cuda": False, "seq_length": 1, "hdf5_cache_mode": "low_dim", "num_data_workers": 0},
           "observation": {"modalities": {"obs": {
               "low_dim": ["robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos"],
               "rgb": ["agentview_left_image", "agentview_right_image"]}},
               "encoder": {"rgb": {"obs_randomizer_class": None}}}}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = "egl"

    def train(config: Path):
        return subprocess.run([str(PEER), "-m", "mobipi_pipeline.peers.robomimic_train", "--config", str(config)],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)

    ok = train(tmp_path / "cfg.json")
    assert ok.returncode == 0, ok.stdout[-3000:] + ok.stderr[-3000:]
    assert "rollout: env=MobipiKitchen, horizon=12" in ok.stdout and "Env: MobipiKitchen" in ok.stdout
    logs = json.loads(ok.stdout.split("Env: MobipiKitchen\n")[1].split("}")[0] + "}")
    assert logs["Horizon"] <= 12 and logs["Success_Rate"] in (0.0, 1.0)
    assert ok.stdout.rstrip().endswith("robomimic train: finished run successfully")
    # an observation the demos do not have: robomimic fails, and so does the exit status (its own script: 0)
    cfg["observation"]["modalities"]["obs"]["low_dim"].append("robot0_joint_pos")
    cfg["train"]["output_dir"] = str(tmp_path / "out_bad")  # (robomimic asks before it reuses an output folder)
    (tmp_path / "bad.json").write_text(json.dumps(cfg))
    bad = train(tmp_path / "bad.json")
    assert bad.returncode == 1, bad.stdout[-2000:] + bad.stderr[-2000:]
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith("robomimic train failed: ") and "robot0_joint_pos" in last, last
    (tmp_path / "broken.json").write_text("{")
    broken = train(tmp_path / "broken.json")
    assert broken.returncode == 2 and "broken.json" in broken.stderr
