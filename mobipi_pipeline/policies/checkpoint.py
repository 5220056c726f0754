"""Self-describing policy checkpoints: a folder with ``policy.json`` (format, algorithm, task, config, the
normalisation statistics, the training data and summary) and ``weights.pt`` (the state dict; the EMA weights
for Diffusion Policy). Written to a temp folder and renamed, so a crash never leaves half a checkpoint.

``read_policy_meta`` and ``load_policy`` also take another library's policy: a robomimic ``.pth``
(``policies/robomimic.py``), a LeRobot ``pretrained_model`` folder (``policies/lerobot.py``), or a folder that
imported one (``policies/foreign.py``: its ``policy.json`` says ``mobipi-policy/import`` and names the file or
folder beside it). A LeRobot policy whose training set has moved does not know its task (``task`` None)."""

from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path

import torch

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.policies.config import config_from_dict, config_to_dict
from mobipi_pipeline.policies.normalizer import Normalizer

FORMAT = "mobipi-policy/2"
# /1: trained on the recorded quaternion signs (before sim.geometry.hemisphere_quat); still loaded, and run so
RAW_QUAT_FORMATS = ("mobipi-policy/1",)
IMPORT_FORMAT = "mobipi-policy/import"  # a folder holding another library's checkpoint (policies/foreign.py)
UNKNOWN = ("expected a checkpoint folder (policy.json and weights.pt inside, as `mobipi policy train` writes), a "
           "robomimic .pth or a LeRobot pretrained_model folder")


def build_policy(cfg, task: str, action_norm: Normalizer, lowdim_norm: Normalizer):
    if cfg.algo == "bet":
        from mobipi_pipeline.policies.bet import BeTPolicy

        return BeTPolicy(cfg, task, action_norm, lowdim_norm)
    from mobipi_pipeline.policies.diffusion import DiffusionPolicy

    return DiffusionPolicy(cfg, task, action_norm, lowdim_norm)


def save_policy(policy, out_dir: str | Path, extra: dict | None = None) -> Path:
    out = Path(out_dir).expanduser().resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        meta = {"format": FORMAT, "algo": policy.algo, "task": policy.task, "config": config_to_dict(policy.cfg),
                "action_norm": policy.action_norm.to_dict(), "lowdim_norm": policy.lowdim_norm.to_dict(),
                **(extra or {})}
        (tmp / "policy.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
        torch.save(state, tmp / "weights.pt")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return out


def read_policy_meta(path: str | Path) -> dict:
    path = Path(path)
    if path.is_file():
        if path.suffix != ".pth":
            raise CheckpointError(f"checkpoint {path}: unknown format ({UNKNOWN})")
        from mobipi_pipeline.policies.robomimic import read_robomimic_meta

        return read_robomimic_meta(path)
    if not path.is_dir():
        raise CheckpointError(f"checkpoint {path} is not a folder (expected policy.json and weights.pt inside)")
    if not (path / "policy.json").is_file():
        from mobipi_pipeline.policies.lerobot import is_lerobot_folder, lerobot_model_dir, read_lerobot_meta

        if is_lerobot_folder(lerobot_model_dir(path)):
            return read_lerobot_meta(path)
        raise CheckpointError(f"checkpoint {path} has no policy.json ({UNKNOWN})")
    meta = _read_json(path)
    if meta.get("format") == IMPORT_FORMAT:
        if not isinstance(meta.get("file"), str) or not (path / meta["file"]).exists():
            raise CheckpointError(f"checkpoint {path}/policy.json names a file {meta.get('file')!r} it does not hold")
        return {**meta, "file": str((path / meta["file"]).resolve())}
    for name in ("policy.json", "weights.pt"):
        if not (path / name).is_file():
            raise CheckpointError(f"checkpoint {path} has no {name}")
    if meta.get("format") not in (FORMAT, *RAW_QUAT_FORMATS):
        raise CheckpointError(f"checkpoint {path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    missing = [k for k in ("task", "config", "action_norm", "lowdim_norm") if k not in meta]
    if missing:
        raise CheckpointError(f"checkpoint {path}/policy.json lacks {', '.join(missing)}")
    return meta


def _read_json(path: Path) -> dict:
    try:
        meta = json.loads((path / "policy.json").read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise CheckpointError(f"checkpoint {path}/policy.json is not UTF-8 text ({e.reason} at byte {e.start})") \
            from None
    except json.JSONDecodeError as e:
        raise CheckpointError(f"checkpoint {path}/policy.json is not valid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint {path}/policy.json holds a JSON {type(meta).__name__}, expected an object")
    return meta


def check_task(path, meta: dict, task: str | None) -> None:
    """``task`` (when given) must be the one the checkpoint was trained for (where it knows it)."""
    if task is not None and meta.get("task") not in (None, task):
        raise CheckpointError(f"checkpoint {path} is a {meta['task']!r} policy, not {task!r}")


def load_policy(path: str | Path, task: str | None = None, device: str | torch.device = "cpu"):
    """Load a checkpoint (folder, or another library's file); ``task`` (when given) must be the task the policy was
    trained for."""
    path = Path(path).expanduser()
    meta = read_policy_meta(path)
    check_task(path, meta, task)
    if meta.get("peer") == "robomimic":
        from mobipi_pipeline.policies.robomimic import RobomimicPolicy

        return RobomimicPolicy(meta["file"], meta, device=str(device))
    if meta.get("peer") == "lerobot":
        from mobipi_pipeline.policies.lerobot import LerobotPolicy

        return LerobotPolicy(meta["file"], meta, device=str(device), task=task)
    try:
        cfg = config_from_dict(meta["config"])
        policy = build_policy(cfg, meta["task"], Normalizer.from_dict(meta["action_norm"]),
                              Normalizer.from_dict(meta["lowdim_norm"]))
        state = torch.load(path / "weights.pt", map_location="cpu", weights_only=True)
        policy.load_state_dict(state)
    except Exception as e:  # a truncated, foreign or mismatched weights file: say which checkpoint, and why
        why = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise CheckpointError(f"checkpoint {path} cannot be loaded: {why}") from e
    policy.meta = meta
    policy.hemisphere_quat = meta["format"] not in RAW_QUAT_FORMATS
    return policy.to(device).eval()
