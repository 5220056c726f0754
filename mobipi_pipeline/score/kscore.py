"""K(p) for batches of base poses.

Order of checks (cheap first): view-cone prior (code -3), K_col collision / floor margin on the occupancy grid
(code -2), then one batched render of the survivors: K_obj, the target's label covering at least
``visible_fraction`` of either base camera's image (code -1), then one batched DINO pass for the visible ones:
K_id (dense patch similarity to the feature bank). K = K_id where all checks pass, else 0; codes are kept for
plots. With ``kobj="placement"`` (the default, an extension: ``score/placement.py``) K_obj is also graded:
K = K_id x K_place, the overlap of where the target sits in the render with where the bank's first frames show
it; ``kobj="visible"`` is the reference's gate alone. Only scores, codes and poses are returned (no images), so
memory stays flat over a search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mobipi_pipeline.features.bank import FeatureBank, k_id, k_id_cls
from mobipi_pipeline.score.placement import k_place, placement_reference
from mobipi_pipeline.sim.geometry import wrap_angle

CODE_CONE, CODE_COLLISION, CODE_NOT_VISIBLE = -3, -2, -1
KOBJ_MODES = ("visible", "placement")


@dataclass
class ScoreConfig:
    cone_half_angle_deg: float = 37.5
    # the pose point at least this far inside the floor rectangle: our rectangle is the floor the scan saw, which
    # ends at the counter fronts, and K_col checks the whole footprint inside it (docs/design/score.md)
    floor_margin: float = 0.0
    # footprint tolerance on the occupancy grid: training poses leave only ~2 cm to the counter, less than a
    # grid cell, so K_col shrinks the footprint by this much (the reference checks a 0.125 m radius only)
    collision_margin: float = -0.05
    visible_fraction: float = 0.005
    top_k: int = 5
    use_kid: bool = True               # ablations: without K_id the score is 1 for every valid pose
    use_kobj: bool = True
    use_kcol: bool = True
    descriptor: str = "dense"          # "dense" | "cls"
    cameras: str = "max"               # K_id over the base cameras: "max" (the reference) | "mean" (an extension)
    # K_obj: "placement" (an extension: the target in view, and graded by where it sits against the bank's first
    # frames; needs a bank with target masks) | "visible" (the reference: the target in view, a 0/1 gate)
    kobj: str = "placement"


@dataclass
class ScoreResult:
    scores: np.ndarray   # (N,) K(p) (0 where rejected)
    codes: np.ndarray    # (N,) -3 / -2 / -1 where rejected, else K
    k_id: np.ndarray     # (N,) nan where not computed
    visible: np.ndarray  # (N,) target pixel fraction (nan where not rendered)
    placement: np.ndarray | None = None  # (N,) K_place with kobj="placement" (nan where not computed)


class PoseScorer:
    def __init__(self, bank: FeatureBank, renderer, dino, occupancy, start_pose, target_label: str,
                 config: ScoreConfig | None = None, floor_rect=None, pipeline: int | None = None):
        """``pipeline``: with a renderer that leaves its output on the device (``SplatRenderer``), score the poses
        that pass the cheap checks this many at a time, rendering the next chunk while the current one is in
        DINO: on CUDA the render runs on a stream of its own (``_terms_pipelined``). None: one render of them
        all, then one DINO pass."""
        self.renderer, self.dino, self.occ = renderer, dino, occupancy
        if pipeline is not None and (isinstance(pipeline, bool) or int(pipeline) < 1):
            raise ValueError(f"pipeline must be a positive number of poses or None, got {pipeline!r}")
        self.pipeline = None if pipeline is None else int(pipeline)
        self.bank = bank.to(dino.device)  # projections and similarities where the descriptors are
        self.start = np.asarray(start_pose, dtype=float)
        self.cfg = config or ScoreConfig()
        # (a splat without labels scores K_id x K_col alone: no target channel to render)
        self.target = renderer.label_names.index(target_label) if self.cfg.use_kobj else -1
        self.floor = np.asarray(floor_rect if floor_rect is not None else occupancy.seen_floor, dtype=float)
        self.evaluations = 0
        if self.cfg.kobj not in KOBJ_MODES:
            raise ValueError(f"ScoreConfig.kobj must be one of {KOBJ_MODES}, got {self.cfg.kobj!r}")
        self.placing = self.cfg.kobj == "placement" and self.cfg.use_kobj
        if self.placing:
            self.place_ref, self.place_cams = placement_reference(self.bank)

    def cheap_codes(self, poses: np.ndarray) -> np.ndarray:
        """0 for poses that pass the cone and collision checks, else their code."""
        codes = np.zeros(len(poses), dtype=np.int64)
        bearing = np.arctan2(poses[:, 1] - self.start[1], poses[:, 0] - self.start[0])
        off = np.abs(wrap_angle(bearing - self.start[2]))
        codes[off > np.radians(self.cfg.cone_half_angle_deg)] = CODE_CONE
        if self.cfg.use_kcol:
            x0, y0, x1, y1 = self.floor
            m = self.cfg.floor_margin
            inside = (poses[:, 0] >= x0 + m) & (poses[:, 0] <= x1 - m) & (poses[:, 1] >= y0 + m) & (poses[:, 1] <= y1 - m)
            free = self.occ.is_free(poses[:, 0], poses[:, 1], poses[:, 2], margin=self.cfg.collision_margin) & inside
            codes[(codes == 0) & ~free] = CODE_COLLISION
        return codes

    def valid_codes(self, poses: np.ndarray) -> np.ndarray:
        """0 for poses that pass the cone and collision checks and (with K_obj) see the target, else their code:
        the checks of ``__call__`` without the DINO pass or K_place (codes >= 0 there exactly where 0 here)."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        codes = self.cheap_codes(poses)
        todo = np.nonzero(codes == 0)[0]
        if len(todo) and self.cfg.use_kobj:
            _, frac, _ = self.renderer.render_target(poses[todo], self.target)
            codes[todo[np.asarray(frac) < self.cfg.visible_fraction]] = CODE_NOT_VISIBLE
        return codes

    def descriptors(self, rgb) -> torch.Tensor:
        """Rendered views (n, cams, H, W, 3) -> DINO tokens (n, cams, 1 + patches, bank dim): CLS first, at the
        bank's DINO input side (so the patch grids match)."""
        B, C = rgb.shape[:2]
        tok = self.dino.tokens(rgb.reshape(B * C, *rgb.shape[2:]), input_size=self.bank.dino_input_size)
        return tok.reshape(B, C, -1, self.bank.mean.shape[0])

    def __call__(self, poses) -> ScoreResult:
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        n = len(poses)
        self.evaluations += n
        codes = self.cheap_codes(poses).astype(float)
        kid = np.full(n, np.nan)
        vis = np.full(n, np.nan)
        place = np.full(n, np.nan) if self.placing else None
        todo = np.nonzero(codes == 0)[0]
        if len(todo):
            if self.cfg.use_kobj and self.cfg.use_kid and self.pipeline and hasattr(self.renderer, "device"):
                vis[todo], p, k = self._terms_pipelined(poses[todo], self.pipeline)
            elif self.cfg.use_kobj:
                vis[todo], p, k = self._terms(poses[todo])
            else:
                rgb, _ = self.renderer.render(poses[todo], labels=False)
                p, k = None, self._kid(rgb) if self.cfg.use_kid else np.ones(len(todo))
            seen = ~np.isnan(k)
            codes[todo[~seen]] = CODE_NOT_VISIBLE
            kid[todo] = k
            if self.placing:
                place[todo] = p
            s = todo[seen]
            codes[s] = kid[s] * place[s] if self.placing else kid[s]
        scores = np.where(codes >= 0, codes, 0.0)
        return ScoreResult(scores=scores, codes=codes, k_id=kid, visible=vis, placement=place)

    def _kid(self, rgb) -> np.ndarray:
        """K_id of rendered views (n, cams, H, W, 3) -> (n,) numpy."""
        return self._kid_tensor(rgb).cpu().numpy()

    def _kid_tensor(self, rgb) -> torch.Tensor:
        tok = self.descriptors(rgb)
        if self.cfg.descriptor == "cls":
            return k_id_cls(self.bank, tok[:, :, 0], self.cfg.top_k)
        return k_id(self.bank, tok[:, :, 1:], self.cfg.top_k, self.cfg.cameras)

    def _place(self, cover) -> torch.Tensor:
        return k_place(self.place_ref, self.place_cams, cover, self.cfg.top_k, views_per_demo=self.bank.views_per_demo)

    def _terms(self, P: np.ndarray):
        """(visible fraction, K_place or None, K_id) for poses ``P`` that passed the cheap checks, each (n,)
        numpy; K_place and K_id are nan where the target is not in view (and K_id 1 without ``use_kid``)."""
        grid = self.place_ref.shape[-1] if self.placing else None
        rgb, frac, cover = self.renderer.render_target(P, self.target, grid)
        seen = frac >= self.cfg.visible_fraction
        keep = torch.as_tensor(seen, device=rgb.device) if torch.is_tensor(rgb) else seen
        kid = np.full(len(P), np.nan)
        place = np.full(len(P), np.nan) if self.placing else None
        if self.placing:
            place[seen] = self._place(cover[torch.as_tensor(seen, device=cover.device)]).cpu().numpy()
        if seen.any():
            kid[seen] = self._kid(rgb[keep]) if self.cfg.use_kid else 1.0
        return frac, place, kid

    def _terms_pipelined(self, P: np.ndarray, chunk: int):
        """As ``_terms``, ``chunk`` poses at a time: chunk i + 1's render is queued (on CUDA on a side stream)
        before chunk i's visibility is read back and its K_place and DINO pass queued on the main stream, so the
        GPU renders while DINO runs and the host never waits for more than the one render it reads. The chunks'
        K terms stay on the device until the end (one copy back)."""
        from contextlib import nullcontext

        dev = torch.device(self.renderer.device)
        cuda = dev.type == "cuda"
        side = torch.cuda.Stream(device=dev) if cuda else None
        main = torch.cuda.current_stream(dev) if cuda else None
        grid = self.place_ref.shape[-1] if self.placing else None
        frac_all = np.empty(len(P))
        seen_all = np.zeros(len(P), bool)
        places, kids = [], []

        def queue_render(i):
            with torch.cuda.stream(side) if cuda else nullcontext():
                rgb, frac, cover = self.renderer.render_target(P[i:i + chunk], self.target, grid, host=False)
                host = torch.empty(frac.shape, dtype=frac.dtype, pin_memory=cuda)
                host.copy_(frac, non_blocking=cuda)
                done = torch.cuda.Event() if cuda else None
                if cuda:
                    done.record(side)
            return i, rgb, host, cover, done

        def finish(i, rgb, host, cover, done):
            if cuda:
                done.synchronize()        # this chunk's render only (the next one may still run)
                main.wait_event(done)
                for t in (rgb, cover):
                    if t is not None:
                        t.record_stream(main)  # freed after main's use, not after the side stream's
            frac = host.numpy()
            seen = frac >= self.cfg.visible_fraction
            frac_all[i:i + len(frac)], seen_all[i:i + len(frac)] = frac, seen
            idx = torch.from_numpy(np.flatnonzero(seen))
            idx = idx.pin_memory().to(dev, non_blocking=True) if cuda else idx  # no wait for the main stream
            if len(idx):
                if self.placing:
                    places.append(self._place(cover[idx]))
                kids.append(self._kid_tensor(rgb[idx]))

        pending = None
        for i in range(0, len(P), chunk):
            nxt = queue_render(i)
            if pending is not None:
                finish(*pending)
            pending = nxt
        finish(*pending)
        kid = np.full(len(P), np.nan)
        place = np.full(len(P), np.nan) if self.placing else None
        if kids:
            kid[seen_all] = torch.cat(kids).cpu().numpy()
            if self.placing:
                place[seen_all] = torch.cat(places).cpu().numpy()
        return frac_all, place, kid
