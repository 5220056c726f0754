"""robomimic's way into the kitchens and back: a demo file's env metadata builds the task through
``robosuite.make`` (as robomimic's ``EnvUtils.create_env_from_metadata`` does); robomimic's own train script, run
in its own environment, evaluates its policy there with rollouts on; and the policies it trains (BC, BC-RNN,
BC-Transformer-GMM) act here as robomimic's own rollout loop has them act, through `mobipi policy eval`, the
lake (a profile's policy_files, through Dagster) and the policy-encoder ablation's features."""

import json
import os
import subprocess
import sys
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


def test_robomimics_train_script_runs_its_rollouts_in_a_kitchen_and_its_exit_status_says_so(robomimic_runs, tmp_path):
    """The module's BC run (rollouts on: one episode of 12 steps in the kitchen) logged its rollout and ended
    well; a config that reads an observation the demos lack fails, and so does the exit status; a config that is
    not JSON is one line, exit 2."""
    _, log = robomimic_runs["bc"]
    assert "rollout: env=MobipiKitchen, horizon=12" in log and "Env: MobipiKitchen" in log
    logs = json.loads(log.split("Env: MobipiKitchen\n")[1].split("}")[0] + "}")
    assert logs["Horizon"] <= 12 and logs["Success_Rate"] in (0.0, 1.0)
    assert log.rstrip().endswith("robomimic train: finished run successfully")
    # an observation the demos do not have: robomimic fails, and so does the exit status (its own script: 0)
    cfg = json.loads((robomimic_runs["bc"][0].parents[4] / "bc.json").read_text())  # (<root>/bc/<name>/<time>/models)
    cfg["observation"]["modalities"]["obs"]["low_dim"].append("robot0_joint_pos")
    cfg["train"]["output_dir"] = str(tmp_path / "out_bad")  # (robomimic asks before it reuses an output folder)
    (tmp_path / "bad.json").write_text(json.dumps(cfg))

    def train(config: Path):
        return subprocess.run([str(PEER), "-m", "mobipi_pipeline.peers.robomimic_train", "--config", str(config)],
                              cwd=ROOT, env=_peer_env(), capture_output=True, text=True, timeout=600)

    bad = train(tmp_path / "bad.json")
    assert bad.returncode == 1, bad.stdout[-2000:] + bad.stderr[-2000:]
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith("robomimic train failed: ") and "robot0_joint_pos" in last, last
    (tmp_path / "broken.json").write_text("{")
    broken = train(tmp_path / "broken.json")
    assert broken.returncode == 2 and "broken.json" in broken.stderr


# robomimic's own rollout loop (its env from the checkpoint's env metadata, its frame-stack wrapper, its
# RolloutPolicy), torch seeded as the project's runner seeds it at a reset: the actions it takes, as JSON
REFERENCE_LOOP = """
import json, sys, torch
from mobipi_pipeline.peers.robomimic_train import _mujoco_py_for_robomimic
_mujoco_py_for_robomimic()
import mobipi_pipeline.peers.robomimic_env
import robomimic.utils.env_utils as EnvUtils, robomimic.utils.file_utils as FileUtils
policy, ckpt = FileUtils.policy_from_checkpoint(ckpt_path=sys.argv[1], device=torch.device("cpu"))
config, _ = FileUtils.config_from_checkpoint(ckpt_dict=ckpt)
env = EnvUtils.create_env_from_metadata(env_meta=ckpt["env_metadata"], render=False, render_offscreen=True,
                                        use_image_obs=True)
env = EnvUtils.wrap_env_from_config(env, config=config)
torch.manual_seed(0)
policy.start_episode()
obs = env.reset()
actions = []
for _ in range(int(sys.argv[2])):
    a = policy(ob=obs)
    actions.append(a.tolist())
    obs, _, _, _ = env.step(a)
print("ACTIONS " + json.dumps(actions))
"""
ALGOS = {"bc": {}, "bc_rnn": {"algo": {"rnn": {"enabled": True, "horizon": 4}}, "train": {"seq_length": 4}},
         "bc_transformer_gmm": {"algo": {"gmm": {"enabled": True}, "transformer": {
             "enabled": True, "context_length": 3, "num_layers": 1, "embed_dim": 64, "num_heads": 2}},
             "train": {"frame_stack": 3}}}


def _peer_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def robomimic_runs(demos, tmp_path_factory):
    """Each algorithm's .pth and log from robomimic's own train script: 3 steps on the demos; BC's run with its
    rollouts on (one episode of 12 steps in the kitchen), the others' off."""
    if not PEER.exists():
        pytest.skip("robomimic's environment is not built (./scripts/setup.sh --peers)")
    root = tmp_path_factory.mktemp("robomimic_models")
    procs = {}
    for algo, more in ALGOS.items():
        rollout = ({"enabled": True, "n": 1, "horizon": 12, "rate": 1, "warmstart": 0} if algo == "bc"
                   else {"enabled": False})
        cfg = {"algo_name": "bc",
               "experiment": {"name": algo, "validate": False, "epoch_every_n_steps": 3, "render_video": False,
                              "save": {"enabled": True, "every_n_epochs": 1},
                              "logging": {"terminal_output_to_txt": False, "log_tb": False},
                              "rollout": rollout},
               "train": {"data": str(demos), "output_dir": str(root / algo), "num_epochs": 1, "batch_size": 4,
                         "cuda": False, "seq_length": 1, "hdf5_cache_mode": "low_dim", "num_data_workers": 0,
                         **more.get("train", {})},
               "algo": more.get("algo", {}),
               "observation": {"modalities": {"obs": {
                   "low_dim": ["robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos"],
                   "rgb": ["agentview_left_image", "agentview_right_image"]}}}}
        (root / f"{algo}.json").write_text(json.dumps(cfg))
        procs[algo] = subprocess.Popen([str(PEER), "-m", "mobipi_pipeline.peers.robomimic_train", "--config",
                                        str(root / f"{algo}.json")], cwd=ROOT, env=_peer_env(),
                                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = {}
    for algo, p in procs.items():
        log, _ = p.communicate(timeout=600)
        assert p.returncode == 0, log[-3000:]
        # (with rollouts on, robomimic names the checkpoint after them too: model_epoch_1_MobipiKitchen_success_0.0)
        (pth,) = (root / algo).glob("*/*/models/model_epoch_1*.pth")
        out[algo] = (pth, log)
    return out


@pytest.fixture(scope="module")
def robomimic_models(robomimic_runs):
    return {algo: pth for algo, (pth, _) in robomimic_runs.items()}


def test_robomimic_policies_act_here_as_in_robomimics_own_rollout_loop(robomimic_models, scenes):
    """Each algorithm's first steps at the training pose: the actions the project's runner takes (its observations,
    robomimic's processing, frame stack and RNN state in the policy's server) are robomimic's own loop's."""
    from mobipi_pipeline.policies.checkpoint import load_policy
    from mobipi_pipeline.policies.runner import runner_for
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.observations import robot_observation
    from mobipi_pipeline.sim.tasks import training_base_pose

    steps = 6
    refs = {algo: subprocess.Popen([str(PEER), "-c", REFERENCE_LOOP, str(pth), str(steps)], cwd=ROOT,
                                   env=_peer_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for algo, pth in robomimic_models.items()}
    spec = scenes("train-0")
    env = KitchenTaskEnv(spec, "close_door", camera_names=(), use_camera_obs=False, camera_size=SIZE)
    try:
        for algo, pth in robomimic_models.items():
            policy = load_policy(pth, task="close_door")
            want = {"bc": "robomimic BC", "bc_rnn": "robomimic BC-RNN",
                    "bc_transformer_gmm": "robomimic BC-Transformer-GMM"}[algo]
            assert policy.algo == want and policy.cameras == ("agentview_left", "agentview_right")
            assert policy.obs_horizon == (3 if algo == "bc_transformer_gmm" else 1)
            runner = runner_for(policy)
            env.reset_episode(0, base_pose=training_base_pose(spec, "close_door"))
            runner.reset(0)
            ours = []
            for _ in range(steps):
                ours.append(runner.act(robot_observation(env, policy.cameras, SIZE)))
                env.step_policy_action(ours[-1])
            policy.close()
            out, err = refs[algo].communicate(timeout=300)
            assert refs[algo].returncode == 0, err[-3000:]
            theirs = np.array(json.loads(out.split("ACTIONS ")[1]))
            assert theirs.shape == (steps, 7)
            np.testing.assert_allclose(np.array(ours), theirs, atol=1e-5, err_msg=algo)
    finally:
        env.close()


def _server_count() -> int:
    """robomimic policy servers still running, after up to 5 s for them to end."""
    import time

    for _ in range(50):
        out = subprocess.run(["pgrep", "-f", "mobipi_pipeline.peers.robomimic_policy_server"], capture_output=True,
                             text=True)
        if not out.stdout.split():
            return 0
        time.sleep(0.1)
    return len(out.stdout.split())


def test_a_robomimic_policy_in_policy_eval_the_lake_and_the_encoder_ablation(robomimic_models, tmp_path,
                                                                             imported_policy, capsys):
    from mobipi_pipeline.benchmark.policy_features import policy_features
    from mobipi_pipeline.cli import main
    from mobipi_pipeline.evaluation.rollout import evaluate
    from mobipi_pipeline.policies.checkpoint import load_policy

    pth = robomimic_models["bc_rnn"]
    out = tmp_path / "eval.parquet"
    assert main(["policy", "eval", "--checkpoint", str(pth), "--task", "close_door", "--scene", "test-0",
                 "--episodes", "2", "--max-steps", "8", "--workers", "2", "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("robomimic BC-RNN close_door in test-0, sigma 0: success 0/2") and out.is_file()
    assert _server_count() == 0  # each worker's policy server ended with its worker
    # a profile's policy_files: the benchmarked policy asset imports the .pth through Dagster, and the lake's
    # checkpoint folder is what rollouts and the encoder ablation read
    md, ckpt = imported_policy("rmimic", pth)
    assert md["algo"].value == "robomimic BC-RNN" and md["library_version"].value == "0.3.0"
    stored = json.loads((ckpt / "policy.json").read_text())
    assert stored["format"] == "mobipi-policy/import" and stored["source"] == str(pth)
    assert (ckpt / "model.pth").read_bytes() == pth.read_bytes()
    rec = evaluate(ckpt, "close_door", "test-0", [[1.5, 3.0, 1.57]], [0], max_steps=4, progress=False)[0]
    assert rec["steps"] == 4 and not rec["success"]
    policy = load_policy(ckpt, task="close_door")
    feats = policy_features(policy)
    frames = np.random.default_rng(0).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    tok = feats.tokens(frames, input_size=SIZE)
    assert feats.channels == 512 and tok.shape[0] == 3 and tok.shape[2] == 512 and tok.shape[1] > 1
    np.testing.assert_allclose(tok[:, 0], tok[:, 1:].mean(1), rtol=1e-4, atol=1e-5)  # the global token: the mean
    with pytest.raises(ValueError, match="48 px images, not the 112"):
        feats.tokens(frames, input_size=112)
    policy.close()
    assert _server_count() == 0


def test_foreign_checkpoints_that_cannot_run_here_get_one_line(tmp_path, capsys):
    """Read from the file alone (no robomimic needed): an unknown format, a checkpoint of another env, one that
    reads an observation the kitchens lack; each one line naming the file, exit 2."""
    import torch

    from mobipi_pipeline.cli import main

    env = {"env_name": "MobipiKitchen", "type": 1, "env_kwargs": {"task": "close_door", "scene": "train-0"}}
    shapes = {"agentview_left_image": [3, 48, 48], "robot0_eef_pos_base": [3], "robot0_joint_pos": [7]}
    ckpt = {"model": {}, "config": json.dumps({"train": {"frame_stack": 1}}), "algo_name": "bc",
            "env_metadata": env, "shape_metadata": {"ac_dim": 7, "all_obs_keys": list(shapes), "all_shapes": shapes}}
    torch.save(ckpt, tmp_path / "joints.pth")
    torch.save({**ckpt, "env_metadata": {**env, "env_name": "Lift"}}, tmp_path / "lift.pth")
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "junk.pth").write_bytes(b"not torch")
    cases = {"notes.txt": "unknown format", "junk.pth": "not a readable torch file",
             "lift.pth": "trained on env 'Lift'", "joints.pth": "reads observation 'robot0_joint_pos'"}
    for name, why in cases.items():
        code = main(["policy", "eval", "--checkpoint", str(tmp_path / name), "--task", "close_door", "--scene",
                     "train-0", "--episodes", "1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and name in err[0] and why in err[0], (name, err)
    assert not (tmp_path / "eval").exists()
