"""LeRobot's policies in the kitchens: ACT and Diffusion Policy trained by ``lerobot-train`` (in LeRobot's own
environment) on ``mobipi demos export-lerobot``'s dataset act here as LeRobot's own evaluation loop has them act,
from the state the export wrote, through `mobipi policy eval`, the lake (a profile's policy_files, through
Dagster) and the policy-encoder ablation's features."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mobipi_pipeline.demos.dataset import DemoDataset, write_dataset
from mobipi_pipeline.demos.mimicgen import generate_demos

ROOT = Path(__file__).resolve().parents[1]
PEER = ROOT / ".peers" / "lerobot" / "bin"
SIZE = 48

# LeRobot's own evaluation path (lerobot-eval's): the policy class and its processors from the folder, the
# observation through lerobot.envs.utils.preprocess_observation ("pixels" by camera, "agent_pos" the state),
# torch seeded as the project's runner seeds it at a reset: the actions it takes, as JSON
REFERENCE_LOOP = """
import json, sys, numpy as np, torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
path, obs_file = sys.argv[1], sys.argv[2]
cfg = PreTrainedConfig.from_pretrained(path)
cfg.device = "cpu"
policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).eval()
pre, post = make_pre_post_processors(policy_cfg=cfg, pretrained_path=path,
                                     preprocessor_overrides={"device_processor": {"device": "cpu"}})
frames = np.load(obs_file)
torch.manual_seed(0)
policy.reset()
actions = []
for t in range(len(frames["state"])):
    pixels = {k[len("img_"):]: frames[k][t] for k in frames.files if k.startswith("img_")}
    obs = preprocess_observation({"pixels": pixels, "agent_pos": frames["state"][t]})
    obs["task"] = [sys.argv[3]]
    with torch.inference_mode():
        actions.append(post(policy.select_action(pre(obs))).reshape(-1).tolist())
print("ACTIONS " + json.dumps(actions))
"""


def _peer_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, "PYTHONPATH": str(ROOT), "HF_HUB_OFFLINE": "1"}


@pytest.fixture(scope="module")
def lerobot_models(scenes, tmp_path_factory):
    """The export of one close_door demo, and a pretrained_model folder of each of ACT and Diffusion from
    lerobot-train on it (3 steps, its CPU defaults but for batch size, no ImageNet download and networks small
    enough for a test: Diffusion's U-Net at (64, 128, 256) channels and 10 denoising steps, not 255 M parameters
    and 100 steps; ACT's feed-forward 512 wide. What the tests compare, the actions of one path against the
    other's, does not depend on the sizes)."""
    if not (PEER / "python").exists():
        pytest.skip("LeRobot's environment is not built (./scripts/setup.sh --peers)")
    from mobipi_pipeline.demos.lerobot_export import export_lerobot

    root = tmp_path_factory.mktemp("lerobot")
    rep = generate_demos("close_door", [scenes("train-0")], num=1, seed=5, camera_size=SIZE, progress=False,
                         num_sources=1)
    demos = write_dataset(root / "demos.hdf5", "close_door", rep.episodes, camera_size=SIZE)
    export_lerobot(demos, root / "export")
    procs = {}
    for kind, more in {"act": ["--policy.pretrained_backbone_weights=null", "--policy.dim_feedforward=512"],
                       "diffusion": ["--policy.down_dims=[64,128,256]", "--policy.num_inference_steps=10"]}.items():
        procs[kind] = subprocess.Popen(
            [str(PEER / "lerobot-train"), f"--policy.type={kind}", *more, "--dataset.repo_id=mobipi/local",
             f"--dataset.root={root / 'export'}", "--steps=3", "--batch_size=2", "--policy.device=cpu",
             f"--output_dir={root / kind}", "--policy.push_to_hub=false", "--save_freq=3", "--num_workers=0",
             "--wandb.enable=false"], cwd=root, env={**_peer_env(), "HF_HOME": str(root / "hf")},
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = {"demos": demos, "export": root / "export"}
    for kind, p in procs.items():
        log, _ = p.communicate(timeout=600)
        assert p.returncode == 0, log[-3000:]
        out[kind] = root / kind / "checkpoints" / "000003"
        assert (out[kind] / "pretrained_model" / "model.safetensors").is_file()
    return out


def test_lerobot_policies_act_here_as_in_lerobots_own_evaluation_path(lerobot_models, scenes, tmp_path):
    """Each policy's first steps at the training pose: the state the runner builds is the export's, and the actions
    it gets are the ones LeRobot's own path (preprocess_observation, processors, select_action) takes from the
    same frames."""
    from mobipi_pipeline.policies.checkpoint import load_policy
    from mobipi_pipeline.policies.runner import runner_for
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.observations import robot_observation
    from mobipi_pipeline.sim.tasks import training_base_pose

    # the export's state of the demo's first frame, rebuilt from the demo's observation
    with DemoDataset(lerobot_models["demos"]) as ds:
        d = ds.demo(ds.demo_names[0])
        first = {k: np.asarray(v[0]) for k, v in d.obs.items()}
    frame0 = pd.read_parquet(lerobot_models["export"] / "data" / "chunk-000" / "file-000.parquet").iloc[0]
    steps = 5
    spec = scenes("train-0")
    env = KitchenTaskEnv(spec, "close_door", camera_names=(), use_camera_obs=False, camera_size=SIZE)
    refs = {}
    try:
        for kind, want in {"act": "lerobot ACT", "diffusion": "lerobot Diffusion Policy"}.items():
            policy = load_policy(lerobot_models[kind], task="close_door")
            assert policy.algo == want and policy.task == "close_door" and policy.meta["camera_size"] == SIZE
            assert policy.cameras == ("agentview_left", "agentview_right", "robot0_eye_in_hand")
            np.testing.assert_allclose(policy.wire_observation(first)["observation.state"],
                                       np.asarray(frame0["observation.state"]), atol=1e-6)
            runner = runner_for(policy)
            env.reset_episode(0, base_pose=training_base_pose(spec, "close_door"))
            runner.reset(0, env.episode_info)
            ours, sent = [], []
            for _ in range(steps):
                obs = robot_observation(env, policy.cameras, SIZE)
                sent.append(policy.wire_observation(obs))
                ours.append(runner.act(obs))
                env.step_policy_action(ours[-1])
            policy.close()
            frames = tmp_path / f"{kind}.npz"
            np.savez(frames, state=np.stack([o["observation.state"] for o in sent]),
                     **{f"img_{c}": np.stack([o[f"observation.images.{c}"] for o in sent]) for c in policy.cameras})
            # LeRobot's own loop on the same frames, beside the next policy's steps
            refs[kind] = (ours, subprocess.Popen(
                [str(PEER / "python"), "-c", REFERENCE_LOOP, str(policy.path), str(frames),
                 env.episode_info["language"]], env=_peer_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True, cwd=ROOT))
        for kind, (ours, ref) in refs.items():
            out, err = ref.communicate(timeout=300)
            assert ref.returncode == 0, err[-3000:]
            theirs = np.array(json.loads(out.split("ACTIONS ")[1]))
            assert theirs.shape == (steps, 7)
            np.testing.assert_allclose(np.array(ours), theirs, atol=1e-5, err_msg=kind)
    finally:
        env.close()
        for _, ref in refs.values():
            if ref.poll() is None:
                ref.kill()
                ref.wait()


def test_a_lerobot_policy_in_policy_eval_the_lake_and_the_encoder_ablation(lerobot_models, tmp_path,
                                                                           imported_policy, capsys):
    from mobipi_pipeline.benchmark.policy_features import policy_features
    from mobipi_pipeline.cli import main
    from mobipi_pipeline.evaluation.rollout import evaluate
    from mobipi_pipeline.policies.checkpoint import load_policy

    out = tmp_path / "eval.parquet"
    assert main(["policy", "eval", "--checkpoint", str(lerobot_models["diffusion"]), "--task", "close_door",
                 "--scene", "test-0", "--episodes", "1", "--max-steps", "6", "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("lerobot Diffusion Policy close_door in test-0, sigma 0: success 0/1") and out.is_file()
    # the lake: a profile's policy_files names lerobot-train's output folder; its latest checkpoint's
    # pretrained_model is copied
    md, ckpt = imported_policy("lrobot", lerobot_models["act"].parents[1])
    assert md["algo"].value == "lerobot ACT" and md["library_version"].value == "0.4.4"
    assert json.loads((ckpt / "policy.json").read_text())["file"] == "model"
    assert (ckpt / "model" / "model.safetensors").read_bytes() == \
        (lerobot_models["act"] / "pretrained_model" / "model.safetensors").read_bytes()
    rec = evaluate(ckpt, "close_door", "test-0", [[1.5, 3.0, 1.57]], [0], max_steps=3, progress=False)[0]
    assert rec["steps"] == 3 and not rec["success"]
    policy = load_policy(ckpt, task="close_door")
    feats = policy_features(policy, camera="agentview_right")
    tok = feats.tokens(np.random.default_rng(0).integers(0, 255, (2, SIZE, SIZE, 3), dtype=np.uint8))
    assert feats.channels == 512 and tok.shape[0] == 2 and tok.shape[2] == 512
    np.testing.assert_allclose(tok[:, 0], tok[:, 1:].mean(1), rtol=1e-4, atol=1e-5)
    policy.close()


def test_lerobot_policies_the_kitchens_cannot_feed_get_one_line(lerobot_models, tmp_path, capsys):
    from mobipi_pipeline.cli import main

    src = lerobot_models["act"] / "pretrained_model"
    cases = {"environment_state": ({"observation.environment_state": {"type": "ENV", "shape": [12]}},
                                   "reads observation 'observation.environment_state'"),
             "state_14": ({"observation.state": {"type": "STATE", "shape": [14]}}, "reads a [14] observation.state")}
    for name, (feature, why) in cases.items():
        bad = tmp_path / name
        bad.mkdir()
        cfg = json.loads((src / "config.json").read_text())
        cfg["input_features"].update(feature)
        (bad / "config.json").write_text(json.dumps(cfg))
        (bad / "model.safetensors").write_bytes((src / "model.safetensors").read_bytes())
        code = main(["policy", "eval", "--checkpoint", str(bad), "--task", "close_door", "--scene", "train-0",
                     "--episodes", "1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and str(bad) in err[0] and why in err[0], (name, err)
    (tmp_path / "empty").mkdir()
    assert main(["policy", "eval", "--checkpoint", str(tmp_path / "empty"), "--task", "close_door", "--scene",
                 "train-0", "--episodes", "1"]) == 2
    assert "LeRobot pretrained_model folder" in capsys.readouterr().err
