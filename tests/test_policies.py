"""BeT and Diffusion Policy on tiny real demos: overfitting, checkpoints, the rollout evaluator, feasibility."""

import json
import math

import h5py
import numpy as np
import pandas as pd
import pytest
import torch

from mobipi_pipeline.cli import main
from mobipi_pipeline.demos.dataset import write_dataset
from mobipi_pipeline.demos.mimicgen import generate_demos
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.evaluation.feasibility import binomial_interval, fit_feasibility, perturbed_poses
from mobipi_pipeline.evaluation.rollout import Deferred, evaluate, write_records
from mobipi_pipeline.policies.checkpoint import CheckpointError, load_policy, save_policy
from mobipi_pipeline.policies.config import preset, with_steps
from mobipi_pipeline.policies.data import load_training_data
from mobipi_pipeline.policies.runner import PolicyRunner
from mobipi_pipeline.policies.train import train_policy
from mobipi_pipeline.sim.geometry import QUAT_REFERENCE_XYZW, hemisphere_quat, mat_to_quat, quat_to_mat
from mobipi_pipeline.sim.tasks import training_base_pose

SIZE = 48


@pytest.fixture(scope="module")
def demo_file(scenes, tmp_path_factory):
    rep = generate_demos("close_drawer", [scenes("train-0")], num=2, seed=3, camera_size=SIZE, progress=False,
                         num_sources=1)
    return write_dataset(tmp_path_factory.mktemp("pol") / "drawer.hdf5", "close_drawer", rep.episodes, camera_size=SIZE)


@pytest.fixture(scope="module")
def trained(demo_file, tmp_path_factory):
    out = {}
    root = tmp_path_factory.mktemp("ckpt")
    for algo in ("bet", "diffusion"):
        cfg = with_steps(preset(algo, "tiny"), 300)
        data = load_training_data(demo_file, cfg.encoder.cameras, mask=None)
        res = train_policy(cfg, data, device="cpu", progress=False)
        path = save_policy(res.policy, root / algo, extra={"camera_size": SIZE})
        out[algo] = (res, path, data)
    return out


@pytest.mark.parametrize("algo", ["bet", "diffusion"])
def test_policy_overfits_saves_and_reloads_bit_identically(trained, algo):
    res, path, data = trained[algo]
    losses = np.asarray(res.losses)
    assert len(losses) == 300
    assert losses[-30:].mean() < 0.5 * losses[:30].mean(), (losses[:30].mean(), losses[-30:].mean())
    again = load_policy(path, task="close_drawer")
    for k, v in res.policy.state_dict().items():
        assert torch.equal(v.cpu(), again.state_dict()[k]), k
    meta = json.loads((path / "policy.json").read_text())
    assert meta["algo"] == algo and meta["task"] == "close_drawer" and len(meta["action_norm"]["low"]) == 7
    B = 3
    feats = torch.randn(B, again.obs_horizon, again.encoder.out_dim)
    a1 = res.policy.predict(feats, torch.Generator().manual_seed(5))
    a2 = again.predict(feats, torch.Generator().manual_seed(5))
    assert a1.shape == (B, again.action_horizon, 7) and torch.equal(a1, a2)
    assert a1.abs().max() <= 1.0 + 1e-6
    # the runner: one 7-D action per call from a real observation, same actions for the same seed
    obs = {f"{c}_image": data.images[c][0] for c in again.cameras}
    obs.update({"robot0_eef_pos_base": data.lowdim[0, :3], "robot0_eef_quat_base": data.lowdim[0, 3:7],
                "robot0_gripper_qpos": data.lowdim[0, 7:9]})
    runs = []
    for _ in range(2):
        r = PolicyRunner(again)
        r.reset(7)
        runs.append(np.stack([r.act(obs) for _ in range(5)]))
    assert runs[0].shape == (5, 7) and np.array_equal(runs[0], runs[1])


def test_policy_reproduces_training_actions_better_than_their_mean(trained):
    """In-distribution: predicted first actions track the demo's actions (not just their average)."""
    _, path, data = trained["bet"]
    pol = load_policy(path)
    idx = np.arange(0, data.num_frames, 5)
    errs, base = [], []
    g = torch.Generator().manual_seed(0)
    mean = data.actions.mean(0)
    for i in idx:
        s = data.starts[data.starts <= i].max()
        o = np.clip(np.arange(i - pol.obs_horizon + 1, i + 1), s, None)
        f = pol.encode({c: torch.as_tensor(data.images[c][o]) for c in pol.cameras}, torch.as_tensor(data.lowdim[o]))
        a = pol.predict(f[None], g)[0, 0].numpy()
        errs.append(np.abs(a - data.actions[i]).mean())
        base.append(np.abs(mean - data.actions[i]).mean())
    assert np.mean(errs) < 0.6 * np.mean(base)


def test_evaluator_one_record_per_pose_and_deterministic(trained, scenes, tmp_path):
    _, path, _ = trained["diffusion"]
    spec = scenes("train-0")
    pose = training_base_pose(spec, "close_drawer")
    poses = [pose, pose + [0.05, -0.03, 0.1], pose + [-0.04, 0.02, -0.05]]
    # the middle pose chosen late (Deferred: while the pool already runs the others), with a note for its record
    late = [poses[0], Deferred(lambda: (poses[1], {"picked": "late"})), poses[2]]
    a = evaluate(path, "close_drawer", spec, late, [4, 5, 6], workers=2, max_steps=12, progress=False)
    b = evaluate(path, "close_drawer", spec, poses, [4, 5, 6], workers=1, max_steps=12, progress=False,
                 video_dir=tmp_path / "videos")
    assert [r["episode"] for r in a] == [0, 1, 2] and [r["seed"] for r in a] == [4, 5, 6]
    for ra, rb in zip(a, b):
        for k in ("success", "steps", "final_state", "base_x", "base_y", "base_yaw", "start_collision"):
            assert ra[k] == rb[k], k
        assert ra["steps"] == 12 == ra["max_steps"] and not ra["success"]
    assert a[1]["base_x"] == pytest.approx(poses[1][0]) and a[1]["picked"] == "late" and "picked" not in a[0]
    assert all((tmp_path / "videos").glob("*.mp4")) and len(list((tmp_path / "videos").glob("*.mp4"))) == 3
    df = pd.read_parquet(write_records(a, tmp_path / "r.parquet"))
    assert len(df) == 3 and set(["success", "steps", "final_state", "base_x"]) <= set(df.columns)


def test_feasibility_fit_recovers_gamma():
    sig = np.arange(0, 0.31, 0.05)
    n = np.full(len(sig), 1000.0)
    fit = fit_feasibility(sig, 0.8 * np.exp(-10 * sig) * n, n)
    assert fit.gamma == pytest.approx(10.0, rel=0.05) and fit.c0 == pytest.approx(0.8, rel=0.05)
    assert fit.phi == pytest.approx(math.log(2) / 10, rel=0.05)
    # sampled counts with zero-success tails: the likelihood fit still lands near the truth
    rng = np.random.default_rng(0)
    n = np.full(len(sig), 40.0)
    k = rng.binomial(40, 0.8 * np.exp(-20 * sig)).astype(float)
    assert (k == 0).any()
    assert fit_feasibility(sig, k, n).gamma == pytest.approx(20.0, rel=0.35)
    assert fit_feasibility(sig, np.zeros(len(sig)), n).gamma == math.inf
    with pytest.raises(InputError):
        fit_feasibility(sig, n + 1, n)


def test_performance_summary_of_one_sigma_has_no_fit_but_keeps_the_counts():
    from mobipi_pipeline.evaluation.performance import summarise

    recs = [{"split": "train", "sigma": 0.0, "success": i < 3} for i in range(5)] + \
           [{"split": "test", "sigma": 0.0, "success": i < 1} for i in range(4)]
    summary, png = summarise(recs, "close_drawer", [0.0])
    assert summary["fit"] == {"c0": None, "gamma": None, "phi": None}
    assert summary["success_training_pose"] == pytest.approx(0.6) and summary["success_test_scenes"] == 0.25
    assert summary["sweep"] == [{"sigma": 0.0, "successes": 3, "episodes": 5}] and png[:4] == b"\x89PNG"
    two, _ = summarise(recs + [{"split": "train", "sigma": 0.2, "success": False}] * 5, "close_drawer", [0.0, 0.2])
    assert two["fit"]["gamma"] is not None and two["fit"]["gamma"] > 0
    # all episodes successes, or none: the interval still holds the rate, so the plot's error bars are not
    # negative (20 of 20 put the upper end a rounding error below 1, and matplotlib refused the plot)
    for k in (20, 0):
        lo, hi = binomial_interval([k], [20])
        assert lo[0] <= k / 20 <= hi[0] and 0 <= lo[0] and hi[0] <= 1
        every, png = summarise([{"split": "train", "sigma": 0.0, "success": i < k} for i in range(20)], "close_drawer",
                               [0.0])
        assert every["success_training_pose"] == k / 20 and png[:4] == b"\x89PNG"
    # all at sigma 0, none at 0.1: gamma ~1e108, whose 109 digits in the legend made matplotlib warn on the console
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        steep, png = summarise([{"split": "train", "sigma": s, "success": s == 0.0} for s in (0.0, 0.0, 0.1, 0.1)],
                               "close_door", [0.0, 0.1])
    assert steep["fit"]["gamma"] > 1e6 and png[:4] == b"\x89PNG"


def test_perturbed_poses_are_seeded_and_scaled():
    p = np.array([1.0, 2.0, 0.5])
    a, b = perturbed_poses(p, 0.1, 400, 3), perturbed_poses(p, 0.1, 400, 3)
    assert np.array_equal(a, b) and np.std(a - p, axis=0) == pytest.approx([0.1] * 3, rel=0.15)
    assert np.array_equal(perturbed_poses(p, 0.0, 3, 3), np.tile(p, (3, 1)))


def test_colour_jitter_is_seeded_bounded_and_keeps_the_image_structure():
    from mobipi_pipeline.policies.encoder import jitter_colors

    x = torch.rand(8, 3, 12, 12) * 2 - 1
    a = jitter_colors(x, 0.3, torch.Generator().manual_seed(4))
    b = jitter_colors(x, 0.3, torch.Generator().manual_seed(4))
    assert torch.equal(a, b) and a.shape == x.shape and a.min() >= -1 and a.max() <= 1
    assert torch.equal(jitter_colors(x, 0.0), x)
    # each image changes, yet stays correlated with its source (colours move, the layout does not)
    diff = (a - x).abs().flatten(1).mean(1)
    corr = torch.stack([torch.corrcoef(torch.stack([a[i].flatten(), x[i].flatten()]))[0, 1] for i in range(8)])
    assert (diff > 1e-3).all() and (corr > 0.6).all()


def _xyzw_to_mat(q):
    return quat_to_mat([q[3], q[0], q[1], q[2]])


def test_policy_quaternion_inputs_stay_on_one_hemisphere(demo_file, trained, tmp_path):
    # constructed: the reset orientation tilted about the base's x and y axes by up to 57 degrees, where the
    # recorded (w >= 0) convention flips the sign of x and y as w crosses zero
    R0 = _xyzw_to_mat(QUAT_REFERENCE_XYZW)
    turns = np.linspace(-1.0, 1.0, 81)
    for axis in (0, 1):
        rec = []
        for a in turns:
            c, s = math.cos(a), math.sin(a)
            tilt = np.eye(3)
            i, j = [k for k in range(3) if k != axis]
            tilt[i, i], tilt[i, j], tilt[j, i], tilt[j, j] = c, -s, s, c
            w, x, y, z = mat_to_quat(tilt @ R0)
            rec.append([x, y, z, w])
        rec = np.asarray(rec, np.float32)
        out = hemisphere_quat(rec)
        assert np.abs(np.diff(rec, axis=0)).max() > 1.0  # the recorded signs do jump here
        assert np.abs(np.diff(out, axis=0)).max() < 0.05
        assert (out @ QUAT_REFERENCE_XYZW > 0).all()
        for q, r in zip(out, rec):  # the same rotations
            np.testing.assert_allclose(_xyzw_to_mat(q), _xyzw_to_mat(r), atol=1e-6)
    # recorded demos: the training inputs are the demos' quaternions on the reference's hemisphere
    data = load_training_data(demo_file, ("agentview_left",), mask=None)
    with h5py.File(demo_file, "r") as f:
        raw = np.concatenate([f["data"][n]["obs"]["robot0_eef_quat_base"][()] for n in data.demo_names])
    q = data.lowdim[:, 3:7]
    assert np.array_equal(np.abs(q), np.abs(raw)) and (q @ QUAT_REFERENCE_XYZW > 0).all()
    # checkpoints of the first format were trained on the recorded signs and are still run on them
    _, path, _ = trained["bet"]
    assert load_policy(path).hemisphere_quat
    old = tmp_path / "v1"
    old.mkdir()
    meta = json.loads((path / "policy.json").read_text())
    assert meta["format"] == "mobipi-policy/2"
    (old / "policy.json").write_text(json.dumps({**meta, "format": "mobipi-policy/1"}))
    (old / "weights.pt").write_bytes((path / "weights.pt").read_bytes())
    assert not load_policy(old).hemisphere_quat
    (old / "policy.json").write_text(json.dumps({**meta, "format": "mobipi-policy/9"}))
    with pytest.raises(CheckpointError, match="format 'mobipi-policy/9'"):
        load_policy(old)


def test_bad_checkpoints_get_clear_errors(trained, tmp_path, capsys):
    _, path, _ = trained["bet"]
    with pytest.raises(CheckpointError, match="not a folder"):
        load_policy(tmp_path / "nope")
    with pytest.raises(CheckpointError, match="'close_drawer' policy, not 'turn_on_stove'"):
        load_policy(path, task="turn_on_stove")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "policy.json").write_text("{not json")
    (broken / "weights.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(broken)
    (broken / "policy.json").write_text((path / "policy.json").read_text())
    with pytest.raises(CheckpointError, match="cannot be loaded"):
        load_policy(broken)
    assert main(["policy", "eval", "--checkpoint", str(path), "--task", "turn_on_stove", "--scene", "train-0",
                 "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "turn_on_stove" in err
    assert main(["policy", "eval", "--checkpoint", str(tmp_path / "nope"), "--task", "close_drawer", "--scene",
                 "train-0", "--episodes", "1"]) == 2
    assert main(["policy", "train", "--algo", "gpt", "--demos", "x.hdf5", "--out", str(tmp_path / "o")]) == 2
    assert main(["policy", "train", "--algo", "bet", "--demos", str(tmp_path / "missing.hdf5"),
                 "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_train_logs_to_mlflow_and_eval_writes_records(demo_file, tmp_path, tmp_lake, capsys):
    out = tmp_path / "ckpt"
    assert main(["policy", "train", "--algo", "diffusion", "--demos", str(demo_file), "--out", str(out),
                 "--steps", "6", "--size", "tiny", "--device", "cpu"]) == 0
    text = capsys.readouterr().out
    assert "trained diffusion for close_drawer: 6 steps" in text and "MLflow: run " in text
    assert "in the UI: http://127.0.0.1:5000/#/experiments/" in text
    import mlflow
    from mlflow.tracking import MlflowClient

    mlflow.set_tracking_uri(f"sqlite:///{tmp_lake / 'mlflow' / 'mlflow.db'}")
    run_id = text.split("MLflow: run ")[1].split()[0]
    hist = MlflowClient().get_metric_history(run_id, "loss")
    assert sorted(m.step for m in hist) == list(range(6))
    records = tmp_path / "rec.parquet"
    assert main(["policy", "eval", "--checkpoint", str(out), "--task", "close_drawer", "--scene", "train-0",
                 "--episodes", "2", "--perturb", "0.05", "--max-steps", "4", "--out", str(records)]) == 0
    assert "success 0/2" in capsys.readouterr().out
    df = pd.read_parquet(records)
    assert len(df) == 2 and (df["sigma"] == 0.05).all() and (df["steps"] == 4).all()


def test_random_shift_is_seeded_and_moves_the_image_by_at_most_its_pad():
    from mobipi_pipeline.policies.encoder import shift_images

    img = torch.zeros(6, 20, 20, 3, dtype=torch.uint8)
    img[:, 8:12, 8:12] = 255  # a bright square in the middle: the shift moves it, the edges pad it
    a = shift_images(img, 3, torch.Generator().manual_seed(1))
    b = shift_images(img, 3, torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and a.shape == img.shape and a.dtype == torch.uint8
    assert torch.equal(shift_images(img, 0), img)
    for k in range(len(a)):
        ys, xs = np.nonzero(a[k, :, :, 0].numpy())
        assert len(ys) == 16  # the whole square, moved: nothing stretched or cut
        assert abs(ys.min() - 8) <= 3 and abs(xs.min() - 8) <= 3
    assert len({(int(np.nonzero(a[k, :, :, 0].numpy())[0].min()), int(np.nonzero(a[k, :, :, 0].numpy())[1].min()))
                for k in range(len(a))}) > 1  # per-image offsets


def test_augmentations_by_name_train_and_round_trip(demo_file, tmp_path):
    from mobipi_pipeline.policies.config import config_from_dict, config_to_dict, with_augment

    cfg = with_augment(with_steps(preset("bet", "tiny"), 3), ["crop", "shift", "color"], shift_pad=2)
    assert cfg.encoder.augment == ("crop", "shift", "color") and cfg.encoder.color_jitter > 0
    data = load_training_data(demo_file, cfg.encoder.cameras, mask=None)
    res = train_policy(cfg, data, device="cpu", progress=False)
    path = save_policy(res.policy, tmp_path / "aug", extra={"camera_size": SIZE})
    assert load_policy(path).cfg.encoder == cfg.encoder
    # small and paper presets augment; a checkpoint written before named augmentations keeps its crop
    for size in ("small", "paper"):
        assert set(preset("bet", size).encoder.augment) == {"crop", "shift", "color"}
    old = config_to_dict(preset("bet", "tiny"))
    del old["encoder"]["augment"]
    assert config_from_dict(old).encoder.augment == ("crop",)
    # eval mode is deterministic whatever the training augmentations (the centre crop only)
    pol = res.policy.eval()
    imgs = {c: torch.as_tensor(data.images[c][:4]) for c in cfg.encoder.cameras}
    low = torch.as_tensor(data.lowdim[:4])
    assert torch.equal(pol.encode(imgs, low), pol.encode(imgs, low))


def test_bad_augmentations_are_refused_before_training(demo_file, tmp_path, capsys):
    from mobipi_pipeline.policies.config import EncoderConfig, with_augment

    with pytest.raises(InputError, match=r"unknown image augmentation 'blur'; valid choices: crop, shift, color"):
        with_augment(preset("bet", "tiny"), ["crop", "blur"])
    with pytest.raises(InputError, match="crop size 60 must be between 1 and the image side 48 px"):
        EncoderConfig(image_size=48, crop_size=60)
    for argv, what in ((["--augment", "crop", "blur"], "'blur'"), (["--shift-pad", "40"], "shift_pad 40")):
        out = tmp_path / "never"
        assert main(["policy", "train", "--algo", "bet", "--demos", str(demo_file), "--out", str(out), "--size",
                     "tiny", "--no-mlflow", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and what in err, err
        assert not out.exists()


@pytest.mark.parametrize("algo", ["bet", "diffusion"])
def test_runner_acts_the_same_without_the_frames_no_plan_reads(trained, scenes, algo):
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.observations import robot_observation

    res, _, _ = trained[algo]
    policy = res.policy
    env = KitchenTaskEnv(scenes("train-0"), "close_drawer", camera_names=(), use_camera_obs=False)
    runs = []
    for skip in (False, True):
        env.reset_episode(7)
        runner = PolicyRunner(policy)
        runner.reset(7, env.episode_info)
        actions, read = [], 0
        for _ in range(14):
            obs = None
            if not skip or runner.needs_observation():
                obs = robot_observation(env, policy.cameras, SIZE)
                read += 1
            actions.append(runner.act(obs))
            env.step_policy_action(actions[-1])
        runs.append((np.array(actions), read, env.sim.get_state().flatten()))
    (a, n_all, state_a), (b, n_read, state_b) = runs
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(state_a, state_b)
    assert n_all == 14
    if algo == "bet":  # a plan every step
        assert n_read == 14
    else:  # tiny: 4 actions a plan from 2 frames
        assert policy.n_action_steps == 4 and policy.obs_horizon == 2
        assert n_read == 7  # a plan's step and the step before the next plan: 2 of every 4
        with pytest.raises(ValueError):
            PolicyRunner(policy).act(None)  # a fresh runner plans at once: it needs the frame
    env.close()
