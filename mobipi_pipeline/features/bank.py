"""Feature banks of the demos' first frames: centred, PCA-reduced, L2-normalised dense descriptors per base
camera (the projection is stored with the bank), plus a CLS-vector bank for the ablation.

DINOv2 descriptors share a large common component (mean cosine ~0.96), so they are centred on the bank's
mean patch before PCA; candidate views are projected with the same mean and basis.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.features.cameras import CAMERA_KEYS
from mobipi_pipeline.io.data_lake import atomic_write_bytes

__all__ = ["CAMERA_KEYS", "FeatureBank", "bank_from_demos", "best_view", "build_bank", "demo_first_frames", "k_id",
           "k_id_cls"]


@dataclass
class FeatureBank:
    task: str
    mean: torch.Tensor          # (D,)
    basis: torch.Tensor         # (D, d) PCA components
    dense: torch.Tensor         # (M, cams, P, d) normalised
    cls_mean: torch.Tensor      # (D,)
    cls: torch.Tensor           # (M, cams, D) centred, normalised
    phrases: list[str] = field(default_factory=list)
    demo_names: list[str] = field(default_factory=list)
    # (M, cams, g, g): the fraction of each of g x g image cells the target covers in each first frame
    # (``target_masks.py``); None in banks built without them (before they existed, or from bare frames)
    target_masks: torch.Tensor | None = None
    # the side the first frames were resized to for DINO (``dense.py``); scorers ask for the same, so candidate
    # views have this bank's patch grid. Banks saved before it existed were built at 224.
    dino_input_size: int = 224
    # images per demo (``view_offsets.py``): the M entries are demo-major, each demo's recorded first view first,
    # then its views at the base offsets; scores take the best of a demo's views before the top-k over demos
    views_per_demo: int = 1

    def to(self, device) -> "FeatureBank":
        """This bank with its tensors on ``device`` (itself when they are there already). Scoring moves the
        bank to the DINO device once, so projections and similarities run where the descriptors are."""
        device = torch.device(device)
        if self.mean.device == device:
            return self
        moved = {k: getattr(self, k).to(device) for k in ("mean", "basis", "dense", "cls_mean", "cls")}
        masks = None if self.target_masks is None else self.target_masks.to(device)
        return replace(self, **moved, phrases=list(self.phrases), demo_names=list(self.demo_names), target_masks=masks)

    def project(self, patches: torch.Tensor) -> torch.Tensor:
        """(..., P, D) raw descriptors -> (..., P, d) centred, projected, normalised."""
        z = (patches.to(self.mean.device) - self.mean) @ self.basis
        return torch.nn.functional.normalize(z, dim=-1)

    def project_cls(self, cls: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.normalize(cls.to(self.cls_mean.device) - self.cls_mean, dim=-1)

    def filtered(self, phrase: str) -> "FeatureBank":
        keep = [i for i, p in enumerate(self.phrases) if p == phrase]
        if not keep:
            raise KeyError(f"bank of {self.task} has no entry with phrase {phrase!r}")
        idx = torch.as_tensor(keep)
        masks = None if self.target_masks is None else self.target_masks[idx.to(self.target_masks.device)]
        return replace(self, dense=self.dense[idx], cls=self.cls[idx], phrases=[self.phrases[i] for i in keep],
                       demo_names=[self.demo_names[i] for i in keep], target_masks=masks)

    def recorded_views(self) -> slice:
        """The entries of the demos' recorded first views (one per demo)."""
        return slice(None, None, self.views_per_demo)

    def save(self, path: Path) -> None:
        """Write atomically (temp file, then rename)."""
        buf = io.BytesIO()
        torch.save({f.name: getattr(self, f.name) for f in fields(self)}, buf)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: Path) -> "FeatureBank":
        """The bank saved at ``path``; an InputError naming the path where it is missing, a folder, or not a
        bank file."""
        import pickle
        import zipfile

        path = Path(path)
        if path.is_dir():
            raise InputError(f"feature bank {path} is a folder, not a bank file (.pt)")
        if not path.is_file():
            raise InputError(f"feature bank {path} does not exist")
        try:
            d = torch.load(path, map_location="cpu", weights_only=False)
        except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, RuntimeError, ValueError) as e:
            raise InputError(f"feature bank {path} is not a bank file ({type(e).__name__})") from e
        names = {f.name for f in fields(cls)}
        if not isinstance(d, dict) or not {"task", "dense"} <= set(d) or not set(d) <= names:
            raise InputError(f"feature bank {path} is not a bank file (no bank fields in it)")
        return cls(**d)


def build_bank(first_frames: dict[str, np.ndarray], dino, task: str, phrase: str, dim: int = 128,
               max_pca_patches: int = 200_000, seed: int = 0, demo_names: list[str] | None = None,
               target_masks: torch.Tensor | None = None, views_per_demo: int = 1) -> FeatureBank:
    """``first_frames``: camera key -> (M, H, W, 3) uint8 (the same M entries for each camera: demo-major,
    ``views_per_demo`` per demo); ``target_masks``: optional (M, cams, g, g) target coverage of g x g image cells
    (``target_masks.py``)."""
    cams = [first_frames[k] for k in CAMERA_KEYS]
    M = len(cams[0])
    if views_per_demo < 1 or M % views_per_demo:
        raise ValueError(f"{task}'s bank: {M} images are not a whole number of demos x {views_per_demo} views")
    raw = torch.stack([dino.tokens(c) for c in cams], 1)  # (M, cams, 1 + P, D), at the model's input side
    patches, cls_tok = raw[:, :, 1:], raw[:, :, 0]
    flat = patches.reshape(-1, patches.shape[-1])
    g = torch.Generator().manual_seed(seed)
    if len(flat) > max_pca_patches:
        flat = flat[torch.randperm(len(flat), generator=g)[:max_pca_patches]]
    mean = flat.mean(0)
    dim = min(dim, flat.shape[1], len(flat))
    _, _, V = torch.linalg.svd(flat - mean, full_matrices=False)
    basis = V[:dim].T.contiguous()
    bank = FeatureBank(task, mean, basis, torch.empty(0), cls_tok.reshape(-1, cls_tok.shape[-1]).mean(0), torch.empty(0),
                       [phrase] * M, list(demo_names) if demo_names else [f"frame_{i}" for i in range(M)],
                       dino_input_size=int(dino.input_size), views_per_demo=int(views_per_demo))
    bank.dense = bank.project(patches)
    bank.cls = bank.project_cls(cls_tok)
    if target_masks is not None:
        shape = tuple(target_masks.shape)
        if len(shape) != 4 or shape[:2] != (M, len(cams)) or shape[2] != shape[3]:
            raise ValueError(f"target_masks of {task}'s bank have shape {shape}, expected ({M}, {len(cams)}, g, g)")
        bank.target_masks = torch.as_tensor(target_masks, dtype=torch.float32)
    return bank


CAMERA_REDUCTIONS = ("max", "mean")


def k_id(bank: FeatureBank, view_patches: torch.Tensor, top_k: int = 5, cameras: str = "max") -> torch.Tensor:
    """K_id for candidate views (B, cams, P, D) raw descriptors -> (B,): per bank image the mean over patch
    positions of same-position cosine similarity, max over cameras, mean of the top-k bank images, clipped at 0.

    ``cameras="mean"`` (an extension; "max" is the reference's) averages the cameras instead: a pose then has
    to match a bank image in every base camera, not just in one of them."""
    if cameras not in CAMERA_REDUCTIONS:
        raise ValueError(f"cameras must be one of {CAMERA_REDUCTIONS}, got {cameras!r}")
    if view_patches.shape[-2] != bank.dense.shape[-2]:
        raise ValueError(f"candidate views have {view_patches.shape[-2]} DINO patches each, but {bank.task}'s bank has "
                         f"{bank.dense.shape[-2]} (built at a {bank.dino_input_size} px DINO input): score views at the "
                         f"bank's input side")
    v = bank.project(view_patches)                       # (B, cams, P, d)
    sim = torch.einsum("bcpd,mcpd->bcm", v, bank.dense.to(v.device)) / v.shape[2]  # (B, cams, M)
    best = best_view(sim.max(1).values if cameras == "max" else sim.mean(1), bank.views_per_demo)  # (B, demos)
    k = min(top_k, best.shape[1])
    return best.topk(k, dim=1).values.mean(1).clamp(min=0.0)


def best_view(per_image: torch.Tensor, views_per_demo: int) -> torch.Tensor:
    """(B, M) scores per bank image -> (B, M / views_per_demo): each demo's best view."""
    if views_per_demo == 1:
        return per_image
    return per_image.reshape(per_image.shape[0], -1, views_per_demo).max(-1).values


def k_id_cls(bank: FeatureBank, view_cls: torch.Tensor, top_k: int = 5) -> torch.Tensor:
    """The CLS-vector ablation of K_id: views (B, cams, D)."""
    v = bank.project_cls(view_cls)
    sim = best_view(torch.einsum("bcd,mcd->bcm", v, bank.cls.to(v.device)).max(1).values, bank.views_per_demo)
    return sim.topk(min(top_k, sim.shape[1]), dim=1).values.mean(1).clamp(min=0.0)


def demo_first_frames(demos_path) -> tuple[str, dict[str, np.ndarray], list[str]]:
    """(task, camera key -> (M, H, W, 3) first frames, demo names) of a validated demo dataset."""
    from mobipi_pipeline.demos.dataset import DemoDataset

    with DemoDataset(demos_path) as ds:
        frames = {k: np.stack(list(ds.first_frames(k).values())) for k in CAMERA_KEYS}
        return ds.task, frames, list(ds.demo_names)


def bank_from_demos(demos_path, dino, dim: int = 128, seed: int = 0, target_masks: bool = True,
                    offsets=None) -> FeatureBank:
    """The task's bank of a demo dataset's first frames, tagged with the task's object phrase; with
    ``target_masks``, also where the target sits in each first frame (re-rendered from the demos' states).
    ``offsets`` (J, 3) (``view_offsets.py``): each demo's first view also rendered with the base moved by
    each offset (the first offset must be zero: the recorded view); target masks come with them."""
    from mobipi_pipeline.features.target_masks import PLACEMENT_GRID, demo_first_views, demo_target_masks
    from mobipi_pipeline.sim.tasks import get_task

    task, frames, names = demo_first_frames(demos_path)
    phrase = get_task(task).object_phrase
    offsets = np.zeros((1, 3)) if offsets is None else np.asarray(offsets, dtype=float).reshape(-1, 3)
    if np.any(offsets[0] != 0.0):
        raise ValueError("bank view offsets: the first must be zero (the recorded first view)")
    if len(offsets) == 1:
        masks = demo_target_masks(demos_path, PLACEMENT_GRID) if target_masks else None
        return build_bank(frames, dino, task, phrase, dim=dim, seed=seed, demo_names=names, target_masks=masks)
    views, masks = demo_first_views(demos_path, PLACEMENT_GRID, offsets)
    J = len(offsets)
    flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in views.items()}
    return build_bank(flat, dino, task, phrase, dim=dim, seed=seed, demo_names=[n for n in names for _ in range(J)],
                      target_masks=masks.reshape(-1, *masks.shape[2:]) if target_masks else None, views_per_demo=J)
