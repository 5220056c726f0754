"""One pose search end to end: a scene's splat, occupancy grid and a task's feature bank -> the seeded start
pose, the scorer, the search (BO, random or CMA-ES), the chosen pose's distance to the training-relative pose
(known in simulation) and the plots. Used by the ``pose_optimisation_runs`` asset and ``mobipi search``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mobipi_pipeline.errors import InputError, unknown_choice
from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
from mobipi_pipeline.search.acquisitions import ACQUISITIONS, REFINEMENTS
from mobipi_pipeline.search.bayes_opt import (SearchResult, bayes_opt_search, cma_search, pose_bounds,
                                              random_search)
from mobipi_pipeline.search.plots import best_so_far_plot, pose_distance, render_strip, topdown_map

METHODS = ("bo", "random", "cma")


@dataclass(frozen=True)
class SearchBudget:
    """A BO search's budget and extensions: ``init`` initial poses, ``iterations`` x ``batch`` BO poses,
    ``refine`` rounds x ``batch`` local refinement poses, initial design inside the cheap checks or not, BO's
    batch acquisition and the refinement's method (``search/acquisitions.py``)."""
    init: int
    iterations: int
    batch: int
    refine: int = 0
    feasible_init: bool = False
    acquisition: str = "qucb"
    refinement: str = "compass"

    def __post_init__(self):
        if self.acquisition not in ACQUISITIONS:
            raise unknown_choice("search acquisition", self.acquisition, ACQUISITIONS)
        if self.refinement not in REFINEMENTS:
            raise unknown_choice("search refinement", self.refinement, REFINEMENTS)

    @classmethod
    def of(cls, profile) -> "SearchBudget":
        return cls(profile.search_init, profile.search_iterations, profile.search_batch, profile.search_refine,
                   profile.search_feasible_init, profile.search_acquisition, profile.search_refinement)

    @classmethod
    def coerce(cls, b) -> "SearchBudget":
        """A SearchBudget from itself or a tuple (init, iterations, batch[, refine[, feasible_init[, acquisition[,
        refinement]]]])."""
        return b if isinstance(b, cls) else cls(*b)


def run_budget(scorer: PoseScorer, spec, task: str, seed: int, budget: SearchBudget, plots: bool = True,
               progress=None, score_training_pose: bool = True) -> "SearchRun":
    """``run_search`` with BO under ``budget``."""
    b = SearchBudget.coerce(budget)
    return run_search(scorer, spec, task, seed, "bo", b.init, b.iterations, b.batch, plots=plots, progress=progress,
                      refine=b.refine, feasible_init=b.feasible_init, score_training_pose=score_training_pose,
                      acquisition=b.acquisition, refinement=b.refinement)


REACH_TOLERANCE = 0.01  # K below the training-relative pose's that still counts as reaching it


@dataclass
class SearchRun:
    task: str
    scene: str
    seed: int
    start_pose: np.ndarray
    training_pose: np.ndarray
    result: SearchResult
    plots: dict[str, bytes] = field(default_factory=dict)
    training_score: float | None = None  # K(p) at the training-relative pose (not counted as an evaluation)
    training_code: int | None = None     # its rejection code (0 = passed every check)
    kobj: str = ""                       # the score's K_obj mode (``ScoreConfig.kobj``)

    @property
    def distance(self) -> tuple[float, float]:
        pos, yaw = pose_distance(self.result.best_pose[:3], self.training_pose)
        return float(pos), float(yaw)

    def save(self, folder: Path) -> None:
        """The history (``history_seed<K>.npz``) and the plots (``<name>_seed<K>.png``) into ``folder``."""
        r, k = self.result, self.seed
        np.savez_compressed(Path(folder) / f"history_seed{k}.npz", poses=r.poses, scores=r.scores, codes=r.codes,
                            iteration=r.iteration, start=self.start_pose, training=self.training_pose)
        for name, png in self.plots.items():
            (Path(folder) / f"{name}_seed{k}.png").write_bytes(png)

    def summary(self) -> dict:
        pos, yaw = self.distance
        r = self.result
        return {"task": self.task, "scene": self.scene, "seed": self.seed, "method": r.method,
                "chosen_pose": [round(float(v), 4) for v in r.best_pose], "best_score": r.best_score,
                "distance_cm": round(100 * pos, 1), "yaw_error_deg": round(float(np.degrees(yaw)), 1),
                "evaluations": int(len(r.scores)), "seconds": round(r.seconds, 2),
                "start_pose": [round(float(v), 4) for v in self.start_pose],
                "training_pose": [round(float(v), 4) for v in self.training_pose],
                "codes": {str(c): int((r.codes == c).sum()) for c in (-3, -2, -1)},
                # a miss with best_score >= training_score is the score's (its optimum lies elsewhere); one below
                # it is the search's (a better pose was there to find)
                "training_pose_score": None if self.training_score is None else round(self.training_score, 4),
                "training_pose_code": self.training_code, "kobj": self.kobj,
                "reaches_training_k": self.reaches_training_k}

    def score_training_pose(self, scorer: PoseScorer) -> None:
        """Score the training-relative pose (one more render, not counted as an evaluation) for the summary's
        ``training_pose_score`` / ``training_pose_code`` and ``reaches_training_k``."""
        at = scorer(self.training_pose[None])
        code = float(at.codes[0])
        self.training_score, self.training_code = float(at.scores[0]), int(code) if code < 0 else 0

    @property
    def reaches_training_k(self) -> bool | None:
        """Whether the best K found is at least K at the training-relative pose less ``REACH_TOLERANCE``; None
        where that pose was not scored or fails a check (then there is no peak there to reach)."""
        if self.training_score is None or self.training_code:
            return None
        return bool(self.result.best_score >= self.training_score - REACH_TOLERANCE)


def make_scorer(spec, task: str, splat_dir, occupancy, bank, start_pose, dino=None, render_size: int = 224,
                backend: str = "auto", config: ScoreConfig | None = None, robot: bool = False) -> PoseScorer:
    """The score of ``task`` in ``spec`` on the splat in ``splat_dir`` (a folder of ``mobipi splat train``, or a
    standard 3DGS ``.ply``); ``robot``: the arm composited onto its renders (``score.robot_layer``). A splat
    without a label channel (a .ply of another tool) has no target mask: the score is then K_id x K_col
    (``scorer.cfg.use_kobj`` False), and its Gaussians must lie in the scene's room."""
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.score.renderers import SplatRenderer

    if bank.task != task:
        raise InputError(f"feature bank is for task {bank.task!r}, not {task!r}")
    layer = None
    if robot:
        from mobipi_pipeline.score.robot_layer import robot_layer

        layer = robot_layer(task, render_size)
    renderer = SplatRenderer.from_folder(Path(splat_dir), size=render_size, backend=backend, robot_layer=layer)
    target = spec.targets[task]
    if Path(splat_dir).suffix.lower() == ".ply":
        from mobipi_pipeline.splats.ply import check_frame

        check_frame(renderer.params, spec, splat_dir)
    if not renderer.label_names:  # no target mask to see the target by: K_obj cannot be scored
        config = dataclasses.replace(config or ScoreConfig(), use_kobj=False)
    elif target not in renderer.label_names:
        raise InputError(f"splat {splat_dir} has no label {target!r} (the target of {task} in {spec.key})")
    dino = dino or DenseDino(load_dinov2(), device=renderer.device)
    return PoseScorer(bank, renderer, dino, occupancy, start_pose, target, config=config, floor_rect=occupancy.seen_floor)


def run_search(scorer: PoseScorer, spec, task: str, seed: int, method: str = "bo", n_init: int = 64,
               iterations: int = 4, batch: int = 5, start_pose=None, plots: bool = True, progress=None,
               refine: int = 0, feasible_init: bool = False, score_training_pose: bool = True,
               gp_device: str | None = None, acquisition: str = "qucb", refinement: str = "compass") -> SearchRun:
    """One search and its record. ``score_training_pose``: also score the training-relative pose for the summary's
    diagnostic (one more render; callers that use only the chosen pose, or time the search, turn it off).
    ``gp_device``: where BO's GP and acquisition run (``bayes_opt_search``'s default: CUDA when present).
    ``acquisition``, ``refinement``: BO's batch acquisition and its refinement's method (``search/acquisitions.py``)."""
    from mobipi_pipeline.sim.tasks import training_base_pose

    if method not in METHODS:
        raise unknown_choice("search method", method, METHODS)
    start = np.asarray(scorer.start if start_pose is None else start_pose, float)
    bounds = pose_bounds(scorer.floor, float(start[2]))
    budget = n_init + (iterations + refine) * batch
    if method == "bo":
        feasible = (lambda P: scorer.cheap_codes(P) == 0) if feasible_init else None
        res = bayes_opt_search(scorer, bounds, n_init, iterations, batch, seed, progress=progress, refine=refine,
                               feasible=feasible, gp_device=gp_device, acquisition=acquisition,
                               refine_method=refinement)
    elif method == "random":
        res = random_search(scorer, bounds, budget, seed)
    else:
        res = cma_search(scorer, bounds, budget, seed)
    run = SearchRun(task, spec.key, int(seed), start, training_base_pose(spec, task), res,
                    kobj=scorer.cfg.kobj if scorer.cfg.use_kobj else "none")
    if score_training_pose:
        run.score_training_pose(scorer)
    if plots:
        run.plots = search_plots(run, scorer)
    return run


def search_plots(run: SearchRun, scorer: PoseScorer) -> dict[str, bytes]:
    """A search's PNGs: the top-down map of every evaluated pose, the best-so-far curve and the render strip."""
    res = run.result
    return {
        "topdown": topdown_map(scorer.occ, res.poses, res.codes, run.training_pose, run.start_pose, res.best_pose,
                               title=f"{run.task} in {run.scene}, seed {run.seed}: {len(res.scores)} evaluations"),
        "best_so_far": best_so_far_plot(res.scores, res.poses, run.training_pose, title=f"{run.task} in {run.scene}"),
        "renders": render_strip(scorer.renderer, res.poses, res.scores),
    }


def random_valid_poses(scorer: PoseScorer, spec, task: str, n: int, seed: int) -> np.ndarray:
    """Up to ``n`` seeded random poses (n, 3) that pass the cone and collision checks and see the target: the
    baseline the search must beat."""
    rng = np.random.default_rng([int(seed), 0x7A1])
    bounds = pose_bounds(scorer.floor, float(scorer.start[2]))
    lo, hi = bounds[:, 0], bounds[:, 1]
    out = []
    for _ in range(50):
        P = lo + rng.uniform(0, 1, (256, len(bounds))) * (hi - lo)
        out.extend(P[scorer.valid_codes(P) == 0])
        if len(out) >= n:
            break
    return np.asarray(out[:n], float).reshape(-1, len(bounds))


def random_valid_summary(scorer: PoseScorer, spec, task: str, n: int, seed: int) -> dict:
    """The baseline beside a search's summary: median position (cm) and yaw (deg) error of
    ``random_valid_poses`` to the training-relative pose, and how many there were."""
    from mobipi_pipeline.sim.tasks import training_base_pose

    pos, yaw = pose_distance(random_valid_poses(scorer, spec, task, n, seed), training_base_pose(spec, task))
    return {"random_valid_median_cm": round(100 * float(np.median(pos)), 1) if len(pos) else None,
            "random_valid_median_yaw_deg": round(float(np.degrees(np.median(yaw))), 1) if len(yaw) else None,
            "random_valid_n": int(len(pos))}


def random_valid_distances(scorer: PoseScorer, spec, task: str, n: int, seed: int) -> np.ndarray:
    """Distances (m) to the training-relative pose of ``random_valid_poses``."""
    from mobipi_pipeline.sim.tasks import training_base_pose

    return pose_distance(random_valid_poses(scorer, spec, task, n, seed), training_base_pose(spec, task))[0]
