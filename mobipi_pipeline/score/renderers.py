"""View renderers for the score: base poses (N, 3) -> both base cameras' RGB and fixture labels.

``SplatRenderer`` is the method's renderer (a labelled Gaussian splat of the scanned room, one batched call
per chunk of poses). ``SimRenderer`` renders the simulator itself through the same camera rig: an oracle for
ablations and for tests that need real images without a trained splat.
"""

from __future__ import annotations

import numpy as np
import torch

from mobipi_pipeline.sim.camera_rig import BASE_CAMERA_RIG, FOVY_DEG, base_cameras_c2w

CAMS = tuple(BASE_CAMERA_RIG)


class SplatRenderer:
    def __init__(self, params: dict, label_names: list[str], size: int = 224, backend: str = "auto",
                 chunk: int | None = None, chunk_bytes: float = 2**31):
        """``chunk``: poses per rasteriser call; by default as many as keep the per-call colour tensor
        (views x Gaussians x channels, which gsplat materialises) under ``chunk_bytes`` (2 GiB): 128 poses of a
        400k-Gaussian splat with ~25 label channels asked for 12.6 GiB and ran out of memory beside other jobs."""
        from mobipi_pipeline.splats.model import get_rasterizer

        self.rasterize, used = get_rasterizer(backend)
        self.device = "cuda" if used == "gsplat" else "cpu"
        self.params = {k: v.detach().to(self.device) for k, v in params.items()}
        self.label_names = list(label_names)
        self.size = size
        n, channels = int(self.params["means"].shape[0]), 3 + len(self.label_names)
        self.chunk = int(chunk or max(1, min(128, chunk_bytes // (n * channels * 4 * len(CAMS)))))
        f = size / (2 * np.tan(np.radians(FOVY_DEG) / 2))
        self.K = torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def render(self, poses: np.ndarray, labels: bool = True):
        from mobipi_pipeline.splats.model import gl_c2w_to_viewmat, render

        rgbs, labs = [], []
        for i in range(0, len(poses), self.chunk):
            p = poses[i:i + self.chunk]
            c2w = np.concatenate([base_cameras_c2w(p, c)[:, None] for c in CAMS], 1).reshape(-1, 4, 4)
            vm = torch.tensor(gl_c2w_to_viewmat(c2w), dtype=torch.float32, device=self.device)
            Ks = self.K.expand(len(vm), 3, 3).contiguous()
            rgb, _, lp, _, _ = render(self.params, vm, Ks, self.size, self.size, self.rasterize, with_labels=labels)
            rgbs.append((rgb.clamp(0, 1) * 255).round().to(torch.uint8).reshape(len(p), len(CAMS), self.size, self.size, 3).cpu())
            if labels:
                labs.append(lp.argmax(-1).reshape(len(p), len(CAMS), self.size, self.size).cpu())
        return torch.cat(rgbs).numpy(), (torch.cat(labs).numpy() if labels else None)


class SimRenderer:
    def __init__(self, env, size: int = 224):
        self.env = env
        self.size = size
        self.label_names = list(env.label_names)

    def render(self, poses: np.ndarray, labels: bool = True):
        rgbs, labs = [], []
        saved = self.env.sim.get_state()
        for p in poses:
            self.env.set_base_pose(p)
            v = self.env.render_views(list(CAMS), self.size, depth=False, segmentation=labels)
            rgbs.append(np.stack([v[c].rgb for c in CAMS]))
            if labels:
                labs.append(np.stack([v[c].labels for c in CAMS]))
        self.env.sim.set_state(saved)
        self.env.sim.forward()
        return np.stack(rgbs), (np.stack(labs) if labels else None)
