"""Export a demo dataset to the LeRobotDataset v3 layout (parquet + JSON metadata), images stored in parquet.

    OUT/meta/info.json                         codebase_version v3.0, fps, features, totals, paths
    OUT/meta/stats.json                        every feature's min / max / mean / std / count (images per channel)
    OUT/meta/tasks.parquet                     task_index, indexed by the task string
    OUT/meta/episodes/chunk-000/file-000.parquet   one row per episode (length, index ranges, tasks)
    OUT/data/chunk-000/file-000.parquet        one row per frame

Images use LeRobot's ``image`` feature type (PNG bytes in a {bytes, path} struct), so no video codec is needed.

The state's end-effector quaternion is by default on the reset orientation's hemisphere
(``sim.geometry.hemisphere_quat``), as this project's policies see it: the recorded w >= 0 convention flips its
x and y ~30 times a demo for no change of pose. ``quat="recorded"`` keeps the recorded signs. info.json names
the convention (``eef_quat_sign``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from mobipi_pipeline.demos.dataset import IMAGE_KEYS, DemoDataset
from mobipi_pipeline.errors import unknown_choice
from mobipi_pipeline.io.data_lake import atomic_output_dir
from mobipi_pipeline.sim.geometry import hemisphere_quat

STATE_KEYS = ("robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos")
QUAT_AT = STATE_KEYS.index("robot0_eef_quat_base")
QUAT_SIGNS = ("hemisphere", "recorded")


def _png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64)
    return {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(), "std": x.std(0).tolist(),
            "count": [int(x.shape[0])]}


def _image_stats(frames: list[np.ndarray]) -> dict:
    """Per-channel stats of uint8 (H, W, 3) frames, as LeRobot keeps them: in [0, 1], shaped (3, 1, 1)."""
    x = np.stack(frames).astype(np.float64) / 255.0  # (n, H, W, 3)
    per = x.reshape(-1, 3)

    def c(v):
        return np.asarray(v).reshape(3, 1, 1).tolist()

    return {"min": c(per.min(0)), "max": c(per.max(0)), "mean": c(per.mean(0)), "std": c(per.std(0)),
            "count": [len(frames)]}


IMAGE_STATS_PER_EPISODE = 100  # frames a camera's stats sample from each episode, evenly spaced


def export_lerobot(dataset_path: str | Path, out_dir: str | Path, fps: int = 20, quat: str = "hemisphere") -> dict:
    """Write the LeRobot v3 layout of ``dataset_path`` into ``out_dir`` (atomically); returns info.json.
    ``quat``: the end-effector quaternion's sign, ``hemisphere`` (continuous) or ``recorded``."""
    from mobipi_pipeline.sim.tasks import task_language

    if quat not in QUAT_SIGNS:
        raise unknown_choice("quaternion sign", quat, QUAT_SIGNS)

    with DemoDataset(dataset_path) as ds:
        task = ds.task
        rows = {k: [] for k in ("observation.state", "action", "timestamp", "frame_index", "episode_index", "index",
                                "task_index")}
        images = {f"observation.images.{k.replace('_image', '')}": [] for k in IMAGE_KEYS}
        episodes = []
        tasks: dict[str, int] = {}
        samples: dict[str, list] = {}  # image frames for the stats
        index = 0
        h = w = None
        for e, name in enumerate(ds.demo_names):
            d = ds.demo(name)
            lang = task_language(task, d.episode_info.get("knob"))
            t_idx = tasks.setdefault(lang, len(tasks))
            T = len(d.actions)
            parts = [np.asarray(d.obs[k], np.float32) for k in STATE_KEYS]
            if quat == "hemisphere":
                parts[QUAT_AT] = hemisphere_quat(parts[QUAT_AT])
            state = np.concatenate(parts, axis=1)
            rows["observation.state"].extend(state.tolist())
            rows["action"].extend(d.actions.astype(np.float32).tolist())
            rows["timestamp"].extend((np.arange(T) / fps).astype(np.float32).tolist())
            rows["frame_index"].extend(range(T))
            rows["episode_index"].extend([e] * T)
            rows["index"].extend(range(index, index + T))
            rows["task_index"].extend([t_idx] * T)
            for k in IMAGE_KEYS:
                col = f"observation.images.{k.replace('_image', '')}"
                images[col].extend({"bytes": _png(img), "path": None} for img in d.obs[k])
                h, w = d.obs[k].shape[1:3]
                pick = np.unique(np.linspace(0, T - 1, min(T, IMAGE_STATS_PER_EPISODE)).round().astype(int))
                samples.setdefault(col, []).extend(np.asarray(d.obs[k][pick]))
            episodes.append({"episode_index": e, "tasks": [lang], "length": T, "data/chunk_index": 0, "data/file_index": 0,
                             "dataset_from_index": index, "dataset_to_index": index + T, "source_demo": name,
                             "scene": d.attrs.get("scene", "")})
            index += T
    img_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    table = pa.table({
        **{k: pa.array(v, type=img_type) for k, v in images.items()},
        "observation.state": pa.array(rows["observation.state"], type=pa.list_(pa.float32(), 9)),
        "action": pa.array(rows["action"], type=pa.list_(pa.float32(), 7)),
        "timestamp": pa.array(rows["timestamp"], type=pa.float32()),
        "frame_index": pa.array(rows["frame_index"], type=pa.int64()),
        "episode_index": pa.array(rows["episode_index"], type=pa.int64()),
        "index": pa.array(rows["index"], type=pa.int64()),
        "task_index": pa.array(rows["task_index"], type=pa.int64()),
    })
    features = {
        **{k: {"dtype": "image", "shape": [int(h), int(w), 3], "names": ["height", "width", "channels"]} for k in images},
        "observation.state": {"dtype": "float32", "shape": [9], "names": ["eef_x", "eef_y", "eef_z", "eef_qx", "eef_qy",
                                                                          "eef_qz", "eef_qw", "gripper_l", "gripper_r"]},
        "action": {"dtype": "float32", "shape": [7], "names": ["dx", "dy", "dz", "dax", "day", "daz", "gripper"]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    info = {"codebase_version": "v3.0", "robot_type": "panda_omron", "fps": fps, "total_episodes": len(episodes),
            "total_frames": index, "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "video_path": None,
            "features": features, "eef_quat_sign": quat, "source_dataset": str(Path(dataset_path).resolve()), "source_task": task}
    state = np.asarray(rows["observation.state"])
    action = np.asarray(rows["action"])
    # every feature has stats, as LeRobot's own writer keeps them (its normalisers look them up by feature)
    stats = {"observation.state": _stats(state), "action": _stats(action),
             **{col: _image_stats(frames) for col, frames in samples.items()},
             **{k: _stats(np.asarray(rows[k], np.float64)[:, None])
                for k in ("timestamp", "frame_index", "episode_index", "index", "task_index")}}
    with atomic_output_dir(out_dir) as tmp:
        (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
        (tmp / "data" / "chunk-000").mkdir(parents=True)
        pq.write_table(table, tmp / "data" / "chunk-000" / "file-000.parquet")
        ep_table = pa.table({k: [e[k] for e in episodes] for k in episodes[0]})
        pq.write_table(ep_table, tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
        # indexed by the task string, as LeRobot reads it (``meta.tasks.iloc[i].name``, ``get_task_index(task)``)
        pd.DataFrame({"task_index": list(tasks.values())}, index=pd.Index(list(tasks), name="task")) \
            .to_parquet(tmp / "meta" / "tasks.parquet")
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return info
