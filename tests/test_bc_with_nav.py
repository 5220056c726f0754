"""The bc_with_nav baseline on tiny real data: mobile demos (navigation segment + manipulation, 10-D actions),
a 10-D BeT trained on them, and its rollout from a start pose through the evaluation's mobile branch."""

import dataclasses

import numpy as np
import pytest
import torch

from mobipi_pipeline.benchmark.evaluation import run_mobile_evaluation
from mobipi_pipeline.demos.dataset import DatasetError, DemoDataset, write_dataset
from mobipi_pipeline.demos.mimicgen import generate_demos
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.policies.checkpoint import load_policy, save_policy
from mobipi_pipeline.policies.config import preset, with_steps
from mobipi_pipeline.policies.data import load_training_data
from mobipi_pipeline.policies.train import train_policy
from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.sim.kitchen_env import BASE_ACTIVE, KitchenTaskEnv
from mobipi_pipeline.sim.start_poses import sample_start_pose
from mobipi_pipeline.sim.tasks import training_base_pose

SIZE = 48
TASK = "close_drawer"


@pytest.fixture(scope="module")
def occupancy(scenes, tmp_path_factory):
    d = tmp_path_factory.mktemp("navocc")
    capture_scan(scenes("train-0"), d / "scan", positions=16, size=64, seed=0)
    write_occupancy(build_occupancy(read_scan(d / "scan")), d / "occ")
    return d / "occ" / "occupancy.npz"


@pytest.fixture(scope="module")
def mobile_demos(scenes, occupancy, tmp_path_factory):
    rep = generate_demos(TASK, [scenes("train-0")], num=2, seed=0, camera_size=SIZE, progress=False, num_sources=1,
                         occupancy={"train-0": str(occupancy)}, max_attempts=4)
    assert rep.successes == 2, rep.attempts
    return rep, write_dataset(tmp_path_factory.mktemp("navdemos") / "nav.hdf5", TASK, rep.episodes, camera_size=SIZE)


def test_mobile_demos_drive_then_manipulate(scenes, mobile_demos):
    rep, path = mobile_demos
    spec = scenes("train-0")
    goal = training_base_pose(spec, TASK)
    for ep in rep.episodes:
        assert ep.actions.shape[1] == 10 and len(ep.actions) == len(ep.states)
        base_on = np.abs(ep.actions[:, 7:]).max(1) > BASE_ACTIVE
        arm_on = np.abs(ep.actions[:, :7]).max(1) > 0
        nav_steps = int(ep.datagen["navigation"][3])
        # the navigation comes first (base only), then the manipulation (arm only): the two never overlap
        assert base_on[: nav_steps // 2].all() and not base_on[nav_steps:].any() and not (base_on & arm_on).any()
        start = ep.datagen["navigation"][:3]
        assert np.linalg.norm(start[:2] - goal[:2]) >= 0.5  # a real drive: the start-pose constraints hold
        assert ep.datagen["navigation"][4] < 0.03            # the base stopped within 3 cm of the training pose
    with DemoDataset(path) as ds:
        ds.validate()
        assert int(ds.data.attrs["action_dim"]) == 10


def test_mixed_action_widths_are_rejected(mobile_demos, tmp_path):
    rep, _ = mobile_demos
    arm_only = dataclasses.replace(rep.episodes[1], actions=rep.episodes[1].actions[:, :7])  # a 7-D arm episode
    with pytest.raises(InputError, match=r"action widths \[7, 10\]"):
        write_dataset(tmp_path / "mixed.hdf5", TASK, [rep.episodes[0], arm_only], camera_size=SIZE)
    assert not list(tmp_path.iterdir())  # nothing half-written
    import h5py

    bad = tmp_path / "bad.hdf5"
    write_dataset(bad, TASK, rep.episodes, camera_size=SIZE)
    with h5py.File(bad, "a") as f:
        f["data"].attrs["action_dim"] = 7
    with pytest.raises(DatasetError, match=r"expected \(T, 7\)"):
        with DemoDataset(bad) as ds:
            ds.validate()


def test_mobile_policy_trains_and_drives_from_the_start_pose(scenes, mobile_demos, occupancy, tmp_path):
    _, path = mobile_demos
    cfg = with_steps(preset("bet", "tiny"), 200)
    data = load_training_data(path, cfg.encoder.cameras, mask=None)
    assert data.actions.shape[1] == 10
    res = train_policy(cfg, data, device="cpu", progress=False)
    losses = np.asarray(res.losses)
    assert losses[-20:].mean() < losses[:20].mean()
    ckpt = save_policy(res.policy, tmp_path / "bc", extra={"camera_size": SIZE})
    again = load_policy(ckpt, task=TASK)
    feats = torch.randn(2, again.obs_horizon, again.encoder.out_dim)
    assert again.predict(feats, torch.Generator().manual_seed(0)).shape[-1] == 10

    spec = scenes("test-0")
    start = sample_start_pose(spec, TASK, seed=0, episode=0)
    recs = run_mobile_evaluation(TASK, spec, None, None, occupancy, None, None, None, None, ["bc_with_nav"], [0], 1,
                                 (8, 0, 1), max_steps=40, progress=False, log=lambda *_: None, mobile_checkpoint=ckpt)
    assert len(recs) == 1 and recs[0]["method"] == "bc_with_nav" and recs[0]["steps"] == 40 == recs[0]["max_steps"]
    r = recs[0]
    np.testing.assert_allclose([r["base_x"], r["base_y"], r["base_yaw"]], start, atol=1e-9)  # placed at the start
    moved = np.hypot(r["final_base_x"] - start[0], r["final_base_y"] - start[1])
    assert moved > 0.01, "the mobile policy's base commands should move the base"
    capped = run_mobile_evaluation(TASK, spec, None, None, occupancy, None, None, None, None, ["bc_with_nav"], [0], 1,
                                   (8, 0, 1), max_steps=40, mobile_max_steps=7, progress=False, log=lambda *_: None,
                                   mobile_checkpoint=ckpt)
    assert capped[0]["steps"] == 7 == capped[0]["max_steps"]  # a mobile method's own limit wins over the fixed methods'
    with pytest.raises(InputError, match="mobile policy checkpoint"):
        run_mobile_evaluation(TASK, spec, None, None, occupancy, None, None, None, None, ["bc_with_nav"], [0], 1,
                              (8, 0, 1), max_steps=5, progress=False, log=lambda *_: None)


def test_mobile_action_modes(scenes):
    env = KitchenTaskEnv(scenes("train-0"), TASK, camera_names=[])
    try:
        env.reset_episode(0)
        a = np.zeros(10)
        a[7] = 0.5
        full = env.mobile_action(a)
        assert full[-1] == 1.0 and np.allclose(env.base_part(full), [0.5, 0, 0])
        a = np.zeros(10)
        a[0], a[7] = 0.3, 0.01  # base part below the threshold -> arm mode
        full = env.mobile_action(a)
        assert full[-1] == -1.0 and np.allclose(env.base_part(full), 0)
        with pytest.raises(InputError, match="10 entries"):
            env.mobile_action(np.zeros(9))
    finally:
        env.close()
