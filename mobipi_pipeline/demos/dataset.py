"""robomimic-layout HDF5 datasets of demonstrations: writer, validating reader.

Layout::

    data/                       attrs: total (frames), num_demos, task, env_args (JSON: everything to rebuild the env),
                                       action_dim (7; 10 for mobile demos: + base forward, side, turn)
      demo_<i>/                 attrs: num_samples, model_file (MJCF), scene, layout_seed, style_seed,
                                       episode_seed, attempt, episode_info (JSON), spec_json (scene spec)
        actions      (T, 7) float32 in [-1, 1]  (OSC delta xyz, axis-angle, gripper[, base forward, side, turn])
        states       (T, D) float64             (simulator state before each action)
        rewards (T,), dones (T,)
        obs/agentview_left_image, obs/agentview_right_image, obs/robot0_eye_in_hand_image  (T, H, W, 3) uint8
        obs/robot0_eef_pos_base (T, 3), obs/robot0_eef_quat_base (T, 4, xyzw), obs/robot0_gripper_qpos (T, 2)
        next_obs/<key>          obs/<key> one frame later (the last repeated): virtual datasets, no extra bytes
        datagen_info/...        source_demo_ids, subtask_boundaries, object_pose, target_pose, eef_pose, seeds
    mask/train, mask/valid, mask/scene_<key>    arrays of demo names

Files are written to a temp path and renamed, so a crash never leaves a half-written dataset.
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from mobipi_pipeline.errors import InputError

IMAGE_KEYS = ("agentview_left_image", "agentview_right_image", "robot0_eye_in_hand_image")
LOWDIM_KEYS = {"robot0_eef_pos_base": 3, "robot0_eef_quat_base": 4, "robot0_gripper_qpos": 2}
ACTION_DIM = 7
ACTION_DIMS = (7, 10)  # arm only; arm + base (mobile demos)


class DatasetError(InputError):
    """A dataset file is truncated or malformed; the message names the demo and field."""


@dataclass
class Demo:
    name: str
    actions: np.ndarray
    states: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    obs: dict[str, np.ndarray]
    attrs: dict
    datagen_info: dict[str, np.ndarray]

    @property
    def episode_info(self) -> dict:
        return json.loads(self.attrs.get("episode_info", "{}"))


def env_args(task: str, camera_size: int, scene: str, cameras=IMAGE_KEYS) -> dict:
    """robomimic's env metadata (its ``get_env_metadata_from_dataset``): a robosuite environment (type 1) that
    ``robosuite.make`` builds from ``env_kwargs`` once ``mobipi_pipeline.peers.robomimic_env`` is imported, in
    ``scene`` (a file's first demo's; each demo's own scene is in its ``spec_json``). ``mobipi`` describes the
    rest (robomimic reads the others)."""
    from importlib.metadata import version

    from mobipi_pipeline.sim.tasks import CONTROL_FREQ, HORIZON

    return {"env_name": "MobipiKitchen", "type": 1, "env_version": version("robosuite"), "env_kwargs": {
        "scene": scene, "task": task, "camera_names": [c.replace("_image", "") for c in cameras],
        "camera_size": camera_size}, "mobipi": {
        "control_freq": CONTROL_FREQ, "horizon": HORIZON, "robot": "PandaOmron",
        "arm_controller": "OSC_POSE delta in the base frame, +-0.05 m / +-0.5 rad per unit",
        "gripper": "GRIP, -1 open / +1 closed", "scene_spec": "per demo: data/<demo>.attrs['spec_json']"}}


def _write_next_obs(g, obs: dict) -> None:
    """``next_obs/<key>``: the observation after each action (the last one repeated at the end), as robomimic's
    ``SequenceDataset`` loads by default. Virtual datasets over ``obs/<key>`` shifted by one frame: no copy."""
    ng = g.create_group("next_obs")
    for k, v in obs.items():
        T = v.shape[0]
        src = h5py.VirtualSource(".", f"{g.name}/obs/{k}", shape=v.shape, dtype=v.dtype)
        layout = h5py.VirtualLayout(shape=v.shape, dtype=v.dtype)
        if T > 1:
            layout[:T - 1] = src[1:T]
        layout[T - 1] = src[T - 1]
        ng.create_virtual_dataset(k, layout)


def write_dataset(path: str | Path, task: str, episodes, camera_size: int = 128, valid_fraction: float = 0.1,
                  extra_attrs: dict | None = None) -> Path:
    """Write generated episodes (``mimicgen.GeneratedEpisode`` with observations) atomically to ``path``."""
    from mobipi_pipeline.demos.mimicgen import episode_attrs

    path = Path(path).expanduser().resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            dims = {int(ep.actions.shape[1]) for ep in episodes}
            if len(dims) != 1 or not dims <= set(ACTION_DIMS):
                raise InputError(f"episodes for {path} have action widths {sorted(dims)}; expected one of {ACTION_DIMS}")
            data.attrs["action_dim"] = dims.pop()
            total = 0
            names = []
            for i, ep in enumerate(episodes):
                if not ep.obs:
                    raise ValueError(f"episode {ep.attempt} has no rendered observations")
                g = data.create_group(f"demo_{i}")
                T = len(ep.actions)
                g.create_dataset("actions", data=ep.actions.astype(np.float32))
                g.create_dataset("states", data=ep.states.astype(np.float64))
                rewards = np.zeros(T, np.float32)
                rewards[-1] = 1.0
                dones = np.zeros(T, np.int64)
                dones[-1] = 1
                g.create_dataset("rewards", data=rewards)
                g.create_dataset("dones", data=dones)
                og = g.create_group("obs")
                for k, v in ep.obs.items():
                    kw = {"compression": "gzip", "compression_opts": 4, "chunks": (1,) + v.shape[1:]} if v.ndim == 4 else {}
                    og.create_dataset(k, data=v, **kw)
                _write_next_obs(g, ep.obs)
                dg = g.create_group("datagen_info")
                for k, v in ep.datagen.items():
                    dg.create_dataset(k, data=v)
                for k, v in episode_attrs(ep).items():
                    g.attrs[k] = v
                g.attrs["num_samples"] = T
                g.attrs["model_file"] = ep.model_xml
                g.attrs["spec_json"] = ep.spec_json
                total += T
                names.append((f"demo_{i}", ep.scene))
            data.attrs["total"] = total
            data.attrs["num_demos"] = len(names)
            data.attrs["task"] = task
            data.attrs["env_args"] = json.dumps(env_args(task, camera_size, names[0][1] if names else ""))
            for k, v in (extra_attrs or {}).items():
                data.attrs[k] = v if isinstance(v, (int, float, str)) else json.dumps(v)
            m = f.create_group("mask")
            n_valid = int(round(valid_fraction * len(names))) if len(names) > 1 else 0
            valid = [n for k, (n, _) in enumerate(names) if k % max(len(names) // max(n_valid, 1), 1) == 0][:n_valid]
            m.create_dataset("valid", data=np.asarray(valid, dtype="S"))
            m.create_dataset("train", data=np.asarray([n for n, _ in names if n not in valid], dtype="S"))
            for scene in sorted({s for _, s in names}):
                m.create_dataset(f"scene_{scene}", data=np.asarray([n for n, s in names if s == scene], dtype="S"))
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _demo_sort_key(name: str):
    try:
        return int(name.split("_", 1)[1])
    except (IndexError, ValueError):
        return 1 << 30


class DemoDataset:
    """Validating reader. ``DemoDataset(path)`` checks the whole file (shapes, lengths, NaNs, masks)."""

    def __init__(self, path: str | Path, validate: bool = True):
        self.path = Path(path)
        if self.path.is_dir():
            raise DatasetError(f"dataset {self.path} is a folder, not an HDF5 file")
        if not self.path.is_file():
            raise DatasetError(f"dataset {self.path} does not exist")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise DatasetError(f"dataset {self.path} cannot be opened (truncated or not HDF5): {e}") from e
        if "data" not in self._f:
            raise DatasetError(f"dataset {self.path}: missing group 'data'")
        self.data = self._f["data"]
        self.demo_names = sorted(self.data.keys(), key=_demo_sort_key)
        if validate:
            self.validate()

    def close(self):
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __len__(self):
        return len(self.demo_names)

    @property
    def task(self) -> str:
        return str(self.data.attrs.get("task", ""))

    @property
    def env_args(self) -> dict:
        return json.loads(self.data.attrs["env_args"])

    def mask(self, name: str) -> list[str]:
        if "mask" not in self._f or name not in self._f["mask"]:
            raise DatasetError(f"dataset {self.path}: no mask {name!r}")
        return [n.decode() for n in self._f["mask"][name][()]]

    def validate(self) -> None:
        where = f"dataset {self.path}"
        for key in ("total", "env_args"):
            if key not in self.data.attrs:
                raise DatasetError(f"{where}: data is missing attribute '{key}'")
        if not self.demo_names:
            raise DatasetError(f"{where}: data holds no demos")
        total = 0
        for name in self.demo_names:
            g = self.data[name]
            for field in ("actions", "states", "rewards", "dones", "obs"):
                if field not in g:
                    raise DatasetError(f"{where}: {name} is missing '{field}'")
            try:
                actions = g["actions"][()]
            except OSError as e:
                raise DatasetError(f"{where}: {name}/actions cannot be read (truncated file?): {e}") from e
            want = int(self.data.attrs.get("action_dim", ACTION_DIM))
            if actions.ndim != 2 or actions.shape[1] != want:
                raise DatasetError(f"{where}: {name}/actions has shape {actions.shape}, expected (T, {want})")
            T = actions.shape[0]
            if not np.isfinite(actions).all():
                bad = int(np.argwhere(~np.isfinite(actions))[0][0])
                raise DatasetError(f"{where}: {name}/actions has a non-finite value at step {bad}")
            if np.abs(actions).max() > 1.0 + 1e-6:
                raise DatasetError(f"{where}: {name}/actions leave the normalised range [-1, 1]")
            for field in ("states", "rewards", "dones"):
                if g[field].shape[0] != T:
                    raise DatasetError(f"{where}: {name}/{field} has {g[field].shape[0]} steps, actions have {T}")
            states = g["states"][()]
            if np.issubdtype(states.dtype, np.number) and not np.isfinite(states).all():
                bad = int(np.argwhere(~np.isfinite(states))[0][0])
                raise DatasetError(f"{where}: {name}/states has a non-finite value at step {bad}")
            for k in IMAGE_KEYS:
                if k not in g["obs"]:
                    raise DatasetError(f"{where}: {name} is missing 'obs/{k}'")
                ds = g["obs"][k]
                if ds.dtype != np.uint8 or ds.ndim != 4 or ds.shape[0] != T or ds.shape[3] != 3:
                    raise DatasetError(f"{where}: {name}/obs/{k} has shape {ds.shape} {ds.dtype}, expected ({T}, H, W, 3) uint8")
            for k, d in LOWDIM_KEYS.items():
                if k not in g["obs"]:
                    raise DatasetError(f"{where}: {name} is missing 'obs/{k}'")
                v = g["obs"][k][()]
                if v.shape != (T, d):
                    raise DatasetError(f"{where}: {name}/obs/{k} has shape {v.shape}, expected ({T}, {d})")
                if not np.isfinite(v).all():
                    raise DatasetError(f"{where}: {name}/obs/{k} has a non-finite value")
            try:
                g["obs"][IMAGE_KEYS[0]][T - 1]  # forces a read of the last chunk: catches truncation
            except OSError as e:
                raise DatasetError(f"{where}: {name}/obs/{IMAGE_KEYS[0]} cannot be read (truncated file?): {e}") from e
            total += T
        if int(self.data.attrs["total"]) != total:
            raise DatasetError(f"{where}: data.attrs['total'] = {int(self.data.attrs['total'])}, demos hold {total} steps")
        if "mask" in self._f:
            for m in self._f["mask"]:
                for n in self._f["mask"][m][()]:
                    if n.decode() not in self.data:
                        raise DatasetError(f"{where}: mask/{m} names {n.decode()}, which is not in data")

    def demo(self, name: str, images: bool = True) -> Demo:
        if name not in self.data:
            raise DatasetError(f"dataset {self.path}: no demo {name!r}")
        g = self.data[name]
        obs = {k: g["obs"][k][()] for k in g["obs"] if images or k not in IMAGE_KEYS}
        dg = {k: g["datagen_info"][k][()] for k in g.get("datagen_info", {})}
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        return Demo(name, g["actions"][()], g["states"][()], g["rewards"][()], g["dones"][()], obs, attrs, dg)

    def first_frames(self, camera: str = "agentview_right_image") -> dict[str, np.ndarray]:
        return {n: self.data[n]["obs"][camera][0] for n in self.demo_names}
