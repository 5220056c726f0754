"""LeRobot 0.4.4 policies (a ``pretrained_model`` folder of ``lerobot-train``, trained on ``mobipi demos
export-lerobot``'s dataset: ACT, Diffusion) behind the project's policy interface.

What the policy reads is read from its folder, not re-declared: its input features (``config.json``: the cameras
as ``observation.images.<camera>``, their size, the 9-D ``observation.state``), its action size, its normalisers
(the pre- and post-processor pipelines beside it, loaded by LeRobot in the server), and from the dataset it was
trained on (``train_config.json``'s ``dataset.root``, where it still exists) the task and the state's quaternion
sign (the export's ``info.json``: ``source_task``, ``eef_quat_sign``). The state is rebuilt from the kitchens'
observation as the export builds it (``demos/lerobot_export.py``). The policy runs in LeRobot's own environment
(``peers/lerobot_policy_server.py``): ``$MOBIPI_LEROBOT_PYTHON``, else ``.peers/lerobot/bin/python``
(``./scripts/setup.sh --peers``), else this interpreter where lerobot imports here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.policies.peer_policy import ENV_KEYS, PeerPolicy, peer_python
from mobipi_pipeline.sim.cameras import BASE_CAMERA_NAMES, EYE_IN_HAND

IMAGES = "observation.images."
STATE = "observation.state"
STATE_DIM = 9  # the export's: eef position, quaternion (xyzw), gripper (demos/lerobot_export.py)
ALGO_NAMES = {"act": "ACT", "diffusion": "Diffusion Policy", "pi0": "pi0", "smolvla": "SmolVLA", "vqbet": "VQ-BeT"}


def is_lerobot_folder(path: Path) -> bool:
    return (path / "config.json").is_file() and (path / "model.safetensors").is_file()


def lerobot_model_dir(path: str | Path) -> Path:
    """``path`` itself where it is a ``pretrained_model`` folder, else the one inside it: a ``lerobot-train``
    checkpoint folder (``checkpoints/000500``) or its output folder (its latest checkpoint, ``checkpoints/last``)."""
    path = Path(path)
    if is_lerobot_folder(path):
        return path
    for inner in (path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if is_lerobot_folder(inner):
            return inner
    return path


def _json(path: Path, what: str) -> dict:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"checkpoint {path.parent}: its {what} {path.name} cannot be read ({e})") from None
    if not isinstance(d, dict):
        raise CheckpointError(f"checkpoint {path.parent}: its {path.name} is not a JSON object")
    return d


def read_lerobot_meta(path: str | Path) -> dict:
    path = lerobot_model_dir(path)
    cfg = _json(path / "config.json", "config")
    inputs = cfg.get("input_features") or {}
    outputs = cfg.get("output_features") or {}
    cams = (*BASE_CAMERA_NAMES, EYE_IN_HAND)
    bad = [k for k in inputs if not ((k.startswith(IMAGES) and k[len(IMAGES):] in cams) or k == STATE)]
    if bad:
        raise CheckpointError(f"checkpoint {path} reads observation {', '.join(map(repr, bad))}, which the kitchens "
                              f"do not provide (they provide {', '.join(IMAGES + c for c in cams)}, {STATE}; "
                              f"from {', '.join(ENV_KEYS)})")
    if STATE in inputs and list(inputs[STATE].get("shape", [])) != [STATE_DIM]:
        raise CheckpointError(f"checkpoint {path} reads a {inputs[STATE].get('shape')} {STATE}, not the kitchens' "
                              f"[{STATE_DIM}] (eef position, quaternion, gripper)")
    cameras = [k[len(IMAGES):] for k in inputs if k.startswith(IMAGES)]
    sizes = {tuple(inputs[IMAGES + c].get("shape", ())) for c in cameras}
    if len(sizes) > 1 or any(len(s) != 3 or s[0] != 3 or s[1] != s[2] for s in sizes):
        raise CheckpointError(f"checkpoint {path} reads images of shapes {sorted(sizes)}: the kitchens render square "
                              "RGB images, one size for all cameras")
    action = list((outputs.get("action") or {}).get("shape", []))
    if action not in ([7], [10]):
        raise CheckpointError(f"checkpoint {path} acts with a {action or 'missing'} action, expected [7] (arm) or "
                              "[10] (arm + base)")
    task, quat, root = None, "hemisphere", None
    if (path / "train_config.json").is_file():
        root = (_json(path / "train_config.json", "training config").get("dataset") or {}).get("root")
    if root and (Path(root) / "meta" / "info.json").is_file():
        info = _json(Path(root) / "meta" / "info.json", "dataset info")
        task, quat = info.get("source_task"), info.get("eef_quat_sign", "hemisphere")
    kind = str(cfg.get("type"))
    return {"format": "lerobot", "peer": "lerobot", "file": str(path.resolve()), "task": task,
            "algo": f"lerobot {ALGO_NAMES.get(kind, kind)}", "type": kind, "cameras": cameras,
            "camera_size": int(next(iter(sizes))[1]) if sizes else 0, "state": STATE in inputs,
            "obs_keys": list(inputs), "frame_stack": int(cfg.get("n_obs_steps", 1)), "action_dim": action[0],
            "quat_sign": quat, "trained_on": root}


class LerobotPolicy(PeerPolicy):
    """A LeRobot policy folder: LeRobot's ``select_action`` takes every observation (its queues of planned actions
    and of past observations live in the server)."""

    peer = "lerobot"
    server_module = "mobipi_pipeline.peers.lerobot_policy_server"

    def __init__(self, path: str | Path, meta: dict | None = None, device: str = "cpu", task: str | None = None):
        meta = dict(meta or read_lerobot_meta(path))
        if meta.get("task") is None:
            meta["task"] = task  # (a policy whose dataset has moved: the task it is run on)
        super().__init__(lerobot_model_dir(path), meta, device)

    @staticmethod
    def python() -> str:
        return peer_python("lerobot", "MOBIPI_LEROBOT_PYTHON")

    def reset_args(self, seed: int, episode_info: dict) -> dict:
        from mobipi_pipeline.sim.tasks import task_language

        language = episode_info.get("language") or (task_language(self.task, episode_info.get("knob"))
                                                     if self.task else "")
        return {"seed": int(seed), "language": language}

    def wire_observation(self, obs: dict) -> dict:
        out = {IMAGES + c: obs[f"{c}_image"] for c in self.cameras}
        if self.meta["state"]:
            from mobipi_pipeline.sim.geometry import hemisphere_quat

            q = np.asarray(obs["robot0_eef_quat_base"], np.float32)
            if self.meta.get("quat_sign", "hemisphere") == "hemisphere":
                q = hemisphere_quat(q)
            out[STATE] = np.concatenate([np.asarray(obs["robot0_eef_pos_base"], np.float32), q,
                                         np.asarray(obs["robot0_gripper_qpos"], np.float32)])
        return out
