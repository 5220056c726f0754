"""View renderers for the score: base poses (N, 3) -> both base cameras' RGB and fixture labels.

``SplatRenderer`` is the method's renderer (a labelled Gaussian splat of the scanned room, one batched call
per chunk of poses). ``SimRenderer`` renders the simulator itself through the same camera rig: an oracle for
ablations and for tests that need real images without a trained splat.
"""

from __future__ import annotations

import threading

import numpy as np
import torch

from mobipi_pipeline.features.target_masks import coverage_grid
from mobipi_pipeline.sim.camera_rig import BASE_CAMERA_RIG, FOVY_DEG, base_cameras_c2w

CAMS = tuple(BASE_CAMERA_RIG)


class SplatRenderer:
    def __init__(self, params: dict, label_names: list[str], size: int = 224, backend: str = "auto",
                 chunk: int | None = None, chunk_bytes: float = 2**31, robot_layer=None, background=1.0):
        """``background``: the colour behind the Gaussians (the splat's ``background``, as it was trained).
        ``chunk``: poses per rasteriser call; by default as many as keep the per-call colour tensor
        (views x Gaussians x channels, which gsplat materialises) under ``chunk_bytes`` (2 GiB): 128 poses of a
        400k-Gaussian splat with ~25 label channels asked for 12.6 GiB and ran out of memory beside other jobs.
        ``robot_layer`` (``score.robot_layer.RobotLayer`` at ``size``): the arm pasted over every render, its
        pixels labelled robot and never the target's."""
        from mobipi_pipeline.splats.model import get_rasterizer

        self.rasterize, used = get_rasterizer(backend)
        self.device = "cuda" if used == "gsplat" else "cpu"
        self.params = {k: v.detach().to(self.device) for k, v in params.items()}
        self.label_names = list(label_names)
        self.size = size
        self.background = background
        self._chunk, self._chunk_bytes = chunk, chunk_bytes
        f = size / (2 * np.tan(np.radians(FOVY_DEG) / 2))
        self.K = torch.tensor([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], dtype=torch.float32, device=self.device)
        self._robot = None
        if robot_layer is not None:
            if robot_layer.size != size or robot_layer.rgb.shape[0] != len(CAMS):
                raise ValueError(f"robot layer is {robot_layer.rgb.shape[0]} cameras x {robot_layer.size} px; the "
                                 f"renderer draws {len(CAMS)} x {size} px")
            self._robot = (torch.as_tensor(robot_layer.rgb, device=self.device)[None],
                           torch.as_tensor(robot_layer.mask, device=self.device)[None])
            self._robot_label = self.label_names.index("robot") if "robot" in self.label_names else -1

    @classmethod
    def from_folder(cls, folder, **kw) -> "SplatRenderer":
        """The renderer of a splat folder (``splat.pt`` + ``splat.json``): its labels and its background."""
        from mobipi_pipeline.splats.model import load_splat

        params, meta = load_splat(folder)
        return cls(params, meta["labels"], background=meta.get("background", 1.0), **kw)

    def chunk_for(self, channels: int, cap: int = 512) -> int:
        """Poses per rasteriser call for ``channels`` rendered channels (see ``__init__``)."""
        n = int(self.params["means"].shape[0])
        return int(self._chunk or max(1, min(cap, self._chunk_bytes // (n * channels * 4 * len(CAMS)))))

    def _chunks(self, poses: np.ndarray, chunk: int, **render_kw):
        """Render ``poses`` ``chunk`` at a time: yields (poses in the chunk, RGB (n, cams, H, W, 3) uint8 on the
        render device, label channels, alpha); label channels and alpha keep the cameras folded into their first
        axis (n * cams, H, W, ...)."""
        from mobipi_pipeline.splats.model import gl_c2w_to_viewmat, render

        for i in range(0, len(poses), chunk):
            p = poses[i:i + chunk]
            c2w = np.concatenate([base_cameras_c2w(p, c)[:, None] for c in CAMS], 1).reshape(-1, 4, 4)
            vm = torch.tensor(gl_c2w_to_viewmat(c2w), dtype=torch.float32, device=self.device)
            Ks = self.K.expand(len(vm), 3, 3).contiguous()
            rgb, _, lp, alpha, _ = render(self.params, vm, Ks, self.size, self.size, self.rasterize,
                                          background=self.background, **render_kw)
            rgb = (rgb.clamp(0, 1) * 255).round().to(torch.uint8).reshape(len(p), len(CAMS), self.size, self.size, 3)
            if self._robot is not None:
                rgb = torch.where(self._robot[1][..., None], self._robot[0], rgb)
            yield len(p), rgb, lp, alpha

    def target_xy(self, name: str) -> np.ndarray:
        """xy centre (2,) of fixture ``name``: the median of the Gaussians whose label it is."""
        if name not in self.label_names:
            raise ValueError(f"splat has no label {name!r}; its labels: {', '.join(self.label_names)}")
        lab = self.params["labels"].argmax(-1).cpu().numpy()
        xyz = self.params["means"].cpu().numpy()[lab == self.label_names.index(name)]
        if len(xyz) == 0:
            raise ValueError(f"splat has no Gaussian labelled {name!r}")
        return np.median(xyz[:, :2], axis=0)

    @torch.no_grad()
    def render(self, poses: np.ndarray, labels: bool = True):
        """RGB (n, cams, H, W, 3) uint8 and, with ``labels``, the argmax label per pixel (n, cams, H, W)."""
        rgbs, labs = [], []
        chunk = self.chunk_for(3 + (len(self.label_names) if labels else 0), cap=128)
        for n, rgb, lp, _ in self._chunks(poses, chunk, with_labels=labels):
            rgbs.append(rgb.cpu())
            if labels:
                lab = lp.argmax(-1).reshape(n, len(CAMS), self.size, self.size)
                if self._robot is not None:
                    lab = torch.where(self._robot[1], torch.full_like(lab, self._robot_label), lab)
                labs.append(lab.cpu())
        return torch.cat(rgbs).numpy(), (torch.cat(labs).numpy() if labels else None)

    @torch.no_grad()
    def render_target(self, poses: np.ndarray, target: int, grid: int | None = None, host: bool = True):
        """What the score needs, left on the render device: RGB (n, cams, H, W, 3) uint8 (a tensor), per pose
        the largest fraction over the cameras of pixels that the ``target`` label holds (n,) numpy (with
        ``host=False`` a tensor on the render device, so that the call does not wait for the GPU), and with
        ``grid`` the target's coverage of each of grid x grid cells per camera (n, cams, grid, grid) (else None).
        Only the target's label channel is rendered: a pixel counts as the target's where that channel holds more
        than half of the pixel's composited label mass (its alpha). ``render``'s argmax agrees wherever at most
        two labels blend in a pixel."""
        rgbs, fracs, covers = [], [], []
        for n, rgb, lp, alpha in self._chunks(poses, self.chunk_for(4), label_subset=[target]):
            rgbs.append(rgb)
            mine = (lp[..., 0] > 0.5 * alpha).float().reshape(n, len(CAMS), self.size, self.size)
            if self._robot is not None:
                mine = mine * (~self._robot[1]).float()
            fracs.append(mine.mean((-1, -2)).amax(1))
            if grid:
                covers.append(coverage_grid(mine, grid))
        frac = torch.cat(fracs)
        return torch.cat(rgbs), (frac.cpu().numpy() if host else frac), (torch.cat(covers) if grid else None)


class SimRenderer:
    """Usable from any thread, one at a time (an evaluation's deferred searches run in its pool's feeder
    thread): each call holds a lock and leaves the env's GL context unbound (``sim.gl_contexts``)."""

    def __init__(self, env, size: int = 224):
        from mobipi_pipeline.sim.gl_contexts import release_current

        self.env = env
        self.size = size
        self.label_names = list(env.label_names)
        self._lock = threading.Lock()
        release_current()  # the env's context was made current in the thread that built it

    def render(self, poses: np.ndarray, labels: bool = True):
        from mobipi_pipeline.sim.gl_contexts import release_current

        rgbs, labs = [], []
        with self._lock:
            saved = self.env.sim.get_state()
            try:
                for p in poses:
                    self.env.set_base_pose(p)
                    v = self.env.render_views(list(CAMS), self.size, depth=False, segmentation=labels)
                    rgbs.append(np.stack([v[c].rgb for c in CAMS]))
                    if labels:
                        labs.append(np.stack([v[c].labels for c in CAMS]))
            finally:
                self.env.sim.set_state(saved)
                self.env.sim.forward()
                release_current()
        return np.stack(rgbs), (np.stack(labs) if labels else None)

    def target_xy(self, name: str) -> np.ndarray:
        """As ``SplatRenderer.target_xy``, from the simulator: the median of the fixture's geom centres."""
        xy = self.env.label_geom_xy(name)
        if len(xy) == 0:
            raise ValueError(f"scene has no geom labelled {name!r}")
        return np.median(xy, axis=0)

    def render_target(self, poses: np.ndarray, target: int, grid: int | None = None):
        """As ``SplatRenderer.render_target``: RGB (n, cams, H, W, 3), per pose the largest fraction over the
        cameras of ``target`` pixels (n,), and with ``grid`` the per-cell coverage (n, cams, grid, grid)."""
        rgb, labels = self.render(poses, labels=True)
        mine = labels == target
        return rgb, mine.mean(axis=(2, 3)).max(1), (coverage_grid(mine, grid) if grid else None)
