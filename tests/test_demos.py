"""MimicGen-style generation, the HDF5 dataset (writer, validating reader), replay and the LeRobot export."""

import json
import shutil

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from mobipi_pipeline.cli import main
from mobipi_pipeline.demos.dataset import DatasetError, DemoDataset, write_dataset
from mobipi_pipeline.demos.lerobot_export import export_lerobot
from mobipi_pipeline.demos.mimicgen import generate_demos
from mobipi_pipeline.demos.replay import replay_demo
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.features.cameras import CAMERA_KEYS
from mobipi_pipeline.features.target_masks import demo_first_views, demo_target_masks
from mobipi_pipeline.sim.geometry import QUAT_REFERENCE_XYZW, hemisphere_quat, world_to_local_xy
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.style import DEMO_STYLE_RANGE, TEST_STYLE_BASE
from mobipi_pipeline.sim.tasks import TASKS, task_language

SIZE = 32  # tiny images keep the suite fast; the pipeline uses 128


@pytest.fixture(scope="module")
def generated(scenes, tmp_path_factory):
    specs = [scenes("train-0"), scenes("train-1")]
    out = {}
    root = tmp_path_factory.mktemp("demos")
    for task in TASKS:
        rep = generate_demos(task, specs, num=2 if task == "turn_on_stove" else 1, seed=11, camera_size=SIZE,
                             progress=False, num_sources=2)
        path = write_dataset(root / f"{task}.hdf5", task, rep.episodes, camera_size=SIZE)
        out[task] = (rep, path)
    return out


@pytest.mark.parametrize("task", list(TASKS))
def test_generated_demos_replay_to_success(generated, task):
    rep, path = generated[task]
    assert rep.successes >= 1 and rep.attempts >= rep.successes
    with DemoDataset(path) as ds:
        assert len(ds) == rep.successes
        for name in ds.demo_names:
            d = ds.demo(name, images=False)
            res = replay_demo(d, task)
            assert res["start_state_error"] < 1e-9
            assert res["success"], res
            info = d.datagen_info
            assert info["source_demo_ids"].shape == (2,)
            assert info["target_pose"].shape == (len(d.actions), 4, 4)
            style = int(d.attrs["style_seed"])
            assert DEMO_STYLE_RANGE[0] <= style < DEMO_STYLE_RANGE[1] and style != TEST_STYLE_BASE


def test_dataset_round_trip(generated):
    rep, path = generated["turn_on_stove"]
    with DemoDataset(path) as ds:
        assert ds.task == "turn_on_stove"
        assert ds.env_args["env_kwargs"]["camera_size"] == SIZE
        assert int(ds.data.attrs["total"]) == sum(len(e.actions) for e in rep.episodes)
        assert sorted(ds.mask("train") + ds.mask("valid")) == sorted(ds.demo_names)
        for name, ep in zip(ds.demo_names, rep.episodes):
            d = ds.demo(name)
            np.testing.assert_array_equal(d.actions, ep.actions)
            np.testing.assert_array_equal(d.states, ep.states)
            for k, v in ep.obs.items():
                np.testing.assert_array_equal(d.obs[k], v)
                # robomimic's next_obs: the next frame, the last repeated (virtual, over obs)
                nxt = ds.data[name]["next_obs"][k]
                assert nxt.is_virtual
                np.testing.assert_array_equal(nxt[()], np.concatenate([v[1:], v[-1:]]))
            assert d.obs["agentview_left_image"].shape == (len(d.actions), SIZE, SIZE, 3)
            assert d.episode_info["knob"] == ep.episode_info["knob"]
            assert d.attrs["model_file"].startswith("<mujoco")
            assert ds.mask(f"scene_{ep.scene}").count(name) == 1


def test_first_frames_differ_but_pose_is_task_relative(generated):
    rep, _ = generated["turn_on_stove"]
    a, b = rep.episodes[:2]
    assert a.scene != b.scene
    fa, fb = a.obs["agentview_right_image"][0].astype(int), b.obs["agentview_right_image"][0].astype(int)
    assert np.abs(fa - fb).mean() > 10  # different layouts and textures
    rel = []
    for ep in (a, b):
        spec = SceneSpec.from_json(ep.spec_json)
        stove = spec.fixture(spec.targets["turn_on_stove"])
        from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

        env = KitchenTaskEnv(spec, "turn_on_stove", camera_names=[], has_offscreen_renderer=False)
        env.reset_episode(ep.episode_seed)
        env.sim.set_state_from_flattened(ep.states[0])
        env.sim.forward()
        pose = env.base_pose()
        env.close()
        rel.append(np.r_[world_to_local_xy((stove.x, stove.y), stove.yaw, pose[:2]), pose[2] - stove.yaw])
    np.testing.assert_allclose(rel[0], rel[1], atol=1e-6)


def test_same_seed_same_demos_serial_or_parallel(generated, scenes):
    """The same seed gives the same demos (actions, images and the model's MJCF), whether they are made in this
    process after other work (the module's stove demos, made after four other tasks') or in fresh worker
    processes."""
    serial, _ = generated["turn_on_stove"]
    par = generate_demos("turn_on_stove", [scenes("train-0"), scenes("train-1")], 2, seed=11, camera_size=SIZE,
                         progress=False, num_sources=2, workers=2)
    assert len(serial.episodes) == len(par.episodes) == 2
    assert [e.attempt for e in serial.episodes] == [e.attempt for e in par.episodes]
    for a, b in zip(serial.episodes, par.episodes):
        np.testing.assert_array_equal(a.actions, b.actions)
        assert a.model_xml == b.model_xml and a.model_xml.startswith("<mujoco")
        for k in ("agentview_left_image", "agentview_right_image"):
            np.testing.assert_array_equal(a.obs[k][0], b.obs[k][0])
            np.testing.assert_array_equal(a.obs[k][-1], b.obs[k][-1])


def _copy(path, tmp_path, name):
    dst = tmp_path / name
    shutil.copy(path, dst)
    return dst


def test_corruptions_are_caught(generated, tmp_path):
    _, path = generated["turn_on_stove"]
    trunc = _copy(path, tmp_path, "trunc.hdf5")
    data = trunc.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated|cannot be"):
        DemoDataset(trunc)
    missing = _copy(path, tmp_path, "missing.hdf5")
    with h5py.File(missing, "a") as f:
        del f["data/demo_1/actions"]
    with pytest.raises(DatasetError, match="demo_1 is missing 'actions'"):
        DemoDataset(missing)
    nan = _copy(path, tmp_path, "nan.hdf5")
    with h5py.File(nan, "a") as f:
        f["data/demo_0/actions"][3, 2] = np.nan
    with pytest.raises(DatasetError, match="demo_0/actions has a non-finite value at step 3"):
        DemoDataset(nan)
    assert main(["demos", "validate", str(nan)]) == 2
    assert main(["demos", "validate", str(path)]) == 0
    inf = _copy(path, tmp_path, "inf.hdf5")
    with h5py.File(inf, "a") as f:
        f["data/demo_0/states"][5, 0] = np.inf
    with pytest.raises(DatasetError, match="demo_0/states has a non-finite value at step 5"):
        DemoDataset(inf)
    with pytest.raises(DatasetError, match="is a folder, not an HDF5 file"):
        DemoDataset(tmp_path)


def test_first_frame_target_masks_re_render_from_the_recorded_states(generated, tmp_path):
    """The target's coverage of the first frames, re-rendered from each demo's ``states[0]`` (the recorded RGB
    comes back exactly); a demo whose state no longer gives its recorded frame is an error naming it."""
    _, path = generated["turn_on_stove"]
    m = demo_target_masks(path, grid=4, progress=False)
    assert m.shape == (2, 2, 4, 4) and float(m.min()) >= 0 and float(m.max()) <= 1
    assert bool((m.mean((-1, -2)).amax(1) > 0.005).all())  # every demo sees the stove in a base camera
    moved = _copy(path, tmp_path, "moved.hdf5")
    with h5py.File(moved, "a") as f:
        f["data/demo_1/states"][0, 1:] += 0.2
    with pytest.raises(InputError, match="demo_1's first agentview_left frame does not re-render"):
        demo_target_masks(moved, grid=4, progress=False)


def test_first_views_at_base_offsets_move_the_image_the_right_way(generated):
    """A bank's first views off the recorded pose (``view_offsets``): the zero offset is the recorded frame
    itself, the others differ; turning the base left (+yaw) moves the stove right in the image, turning it
    right moves it left."""
    _, path = generated["turn_on_stove"]
    offsets = np.array([[0, 0, 0], [0, 0, np.radians(5)], [0, 0, -np.radians(5)], [0.02, 0, 0]])
    frames, masks = demo_first_views(path, 16, offsets, progress=False)
    assert masks.shape == (2, 4, 2, 16, 16)
    with DemoDataset(path) as ds:
        for k in CAMERA_KEYS:
            recorded = np.stack(list(ds.first_frames(k).values()))
            assert frames[k].shape == (2, 4, *recorded.shape[1:])
            np.testing.assert_array_equal(frames[k][:, 0], recorded)
            for j in (1, 2, 3):
                assert np.abs(frames[k][:, j].astype(int) - recorded).mean() > 1.0
    cols = torch.arange(16, dtype=torch.float32)
    for d in range(2):
        cam = int(masks[d, 0].sum((-1, -2)).argmax())   # the camera that sees most of the stove
        centre = [float((masks[d, j, cam].sum(0) * cols).sum() / masks[d, j, cam].sum()) for j in range(3)]
        assert centre[1] > centre[0] + 0.2 and centre[0] > centre[2] + 0.2, centre
    torch.testing.assert_close(masks[:, 0], demo_target_masks(path, grid=16, progress=False))


def test_lerobot_export_matches_episodes(generated, tmp_path):
    _, path = generated["turn_on_stove"]
    out = tmp_path / "lerobot"
    info = export_lerobot(path, out)
    meta = json.loads((out / "meta" / "info.json").read_text())
    assert meta == info and meta["codebase_version"] == "v3.0" and meta["fps"] == 20
    with DemoDataset(path) as ds:
        lengths = [len(ds.data[n]["actions"]) for n in ds.demo_names]
    assert meta["total_episodes"] == len(lengths) and meta["total_frames"] == sum(lengths)
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["length"] for e in eps] == lengths
    assert [e["dataset_to_index"] - e["dataset_from_index"] for e in eps] == lengths
    frames = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert frames.num_rows == sum(lengths)
    assert set(meta["features"]) <= set(frames.column_names)
    import pandas as pd

    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")  # as LeRobot reads it: indexed by the task string
    assert list(tasks.columns) == ["task_index"] and all("burner" in t for t in tasks.index)
    task_of = {int(i): t for t, i in tasks["task_index"].items()}
    with DemoDataset(path) as ds:
        first = task_language("turn_on_stove", ds.demo(ds.demo_names[0]).episode_info.get("knob"))
    assert task_of[frames.column("task_index")[0].as_py()] == first
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert set(stats) == set(meta["features"])  # every feature, images included
    assert len(stats["action"]["mean"]) == 7
    cam = stats["observation.images.agentview_left"]
    assert np.asarray(cam["mean"]).shape == (3, 1, 1) and 0.0 <= np.min(cam["min"]) <= np.max(cam["max"]) <= 1.0
    # the state's quaternion: on the reset's hemisphere by default (same rotations), the recorded signs on request
    with DemoDataset(path) as ds:
        recorded = np.concatenate([ds.demo(n).obs["robot0_eef_quat_base"] for n in ds.demo_names]).astype(np.float32)
    state = np.asarray(frames.column("observation.state").to_pylist(), np.float32)
    assert meta["eef_quat_sign"] == "hemisphere" and np.array_equal(state[:, 3:7], hemisphere_quat(recorded))
    assert (state[:, 3:7] @ QUAT_REFERENCE_XYZW > 0).all() and (recorded @ QUAT_REFERENCE_XYZW < 0).any()
    raw = export_lerobot(path, tmp_path / "raw", quat="recorded")
    raw_state = pq.read_table(tmp_path / "raw" / "data" / "chunk-000" / "file-000.parquet").column("observation.state")
    assert raw["eef_quat_sign"] == "recorded"
    assert np.array_equal(np.asarray(raw_state.to_pylist(), np.float32)[:, 3:7], recorded)
    with pytest.raises(InputError, match="unknown quaternion sign 'w'"):
        export_lerobot(path, tmp_path / "bad", quat="w")
    assert not (tmp_path / "bad").exists()


def test_cli_generate_bad_input(tmp_path, capsys):
    out = tmp_path / "d.hdf5"
    assert main(["demos", "generate", "--task", "fly", "--scene", "train-0", "--num", "1", "--out", str(out)]) == 2
    assert main(["demos", "generate", "--task", "close_door", "--scene", "nowhere", "--num", "1", "--out", str(out)]) == 2
    assert main(["demos", "generate", "--task", "close_door", "--scene", "train-0", "--num", "0", "--out", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "unknown task 'fly'" in err[0] and "unknown scene 'nowhere'" in err[1]
