"""Train a policy on a loaded dataset and write its self-describing checkpoint (used by the CLI and assets)."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.policies.checkpoint import save_policy
from mobipi_pipeline.policies.train import train_policy


def train_and_save(cfg, data, out_dir, device: str | None = "auto", on_step=None, progress: bool = True) -> dict:
    result = train_policy(cfg, data, device=device, on_step=on_step, progress=progress)
    summary = result.summary()
    cam = cfg.encoder.cameras[0]
    save_policy(result.policy, Path(out_dir), extra={
        "camera_size": int(data.images[cam].shape[1]), "dataset": data.source, "demos": len(data.demo_names),
        "frames": data.num_frames, "training": summary, "losses_every_10": result.losses[::10]})
    return {**summary, "demos": len(data.demo_names), "frames": data.num_frames}
