"""Registered placement methods: each picks a base pose for a task in a scene from a start pose.

``mobipi`` (the pose search on the splat), its ablations (without K_id / K_obj / K_col, CLS vectors instead of
dense descriptors, the policy's own encoder instead of DINO), and the baselines ``policy_default`` and
``policy_perturb_5cm`` (the training-relative pose, known in simulation: the upper references),
``nav_to_object`` (a fixed stand-off in front of the target located from the splat's label channel, facing
it; not policy-aware), ``random_valid`` (a random collision-free pose with the target in view) and
``bc_with_nav`` (no placement: a policy trained on mobile demos, navigation + manipulation, runs from the start
pose itself; ``MOBILE_METHODS`` lists such methods, which the evaluation runs with their own checkpoint).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from mobipi_pipeline.errors import InputError, unknown_choice
from mobipi_pipeline.score.kscore import ScoreConfig

NAV_STANDOFF = (0.55, 0.65, 0.75, 0.9, 1.1)   # metres from the target's centre, tried in order


@dataclass
class MethodContext:
    task: str
    spec: object
    start_pose: np.ndarray
    seed: int
    occupancy: object
    splat_dir: Path
    bank: object = None                 # FeatureBank (dense + CLS) of the task's demos
    bank_frames: dict | None = None     # the demos' first frames (for banks of other extractors)
    dino: object = None
    policy_checkpoint: Path | None = None
    search_budget: object = (64, 4, 5)  # a search.pipeline.SearchBudget, or (init, iterations, batch[, refine[, feasible_init]])
    render_size: int = 224
    robot_layer: bool = False           # the arm pasted over the splat's renders (score/robot_layer.py)
    cache: dict = field(default_factory=dict)   # a "renderer" here replaces the splat's (e.g. a SimRenderer)


@dataclass
class Placement:
    pose: np.ndarray
    info: dict = field(default_factory=dict)


METHODS: dict[str, Callable[[MethodContext], Placement]] = {}
ABLATIONS = ("mobipi_no_kid", "mobipi_no_kobj", "mobipi_no_kcol", "mobipi_cls", "mobipi_policy_encoder")
SEARCH_METHODS = ("mobipi",) + ABLATIONS   # their choice is a pose search (seconds): chosen while episodes run
# searches that read neither the policy nor its checkpoint: ``pose_optimisation_runs`` runs them ahead of the
# evaluation, so a new policy reuses them (``mobipi_policy_encoder`` scores with the policy's own encoder)
POLICY_FREE_SEARCHES = tuple(m for m in SEARCH_METHODS if m != "mobipi_policy_encoder")
MOBILE_METHODS = ("bc_with_nav",)  # the policy drives the base itself from the start pose (horizon BC_NAV_HORIZON)
BC_NAV_HORIZON = 800


def register(name: str):
    def deco(fn):
        METHODS[name] = fn
        return fn
    return deco


def choose(name: str, ctx: MethodContext) -> Placement:
    if name not in METHODS:
        raise unknown_choice("placement method", name, METHODS)
    return METHODS[name](ctx)


def _renderer(ctx: MethodContext):
    if "renderer" not in ctx.cache:
        from mobipi_pipeline.score.renderers import SplatRenderer

        layer = None
        if ctx.robot_layer:
            from mobipi_pipeline.score.robot_layer import robot_layer

            layer = robot_layer(ctx.task, ctx.render_size)
        ctx.cache["renderer"] = SplatRenderer.from_folder(Path(ctx.splat_dir), size=ctx.render_size, robot_layer=layer)
    return ctx.cache["renderer"]


def _search(ctx: MethodContext, config: ScoreConfig, dino=None, bank=None) -> Placement:
    from mobipi_pipeline.score.kscore import PoseScorer
    from mobipi_pipeline.search.pipeline import run_budget

    renderer = _renderer(ctx)
    scorer = PoseScorer(bank or ctx.bank, renderer, dino or ctx.dino, ctx.occupancy, ctx.start_pose,
                        ctx.spec.targets[ctx.task], config=config, floor_rect=ctx.occupancy.seen_floor)
    run = run_budget(scorer, ctx.spec, ctx.task, ctx.seed, ctx.search_budget, plots=False,
                     score_training_pose=False)  # the placement needs the chosen pose only
    ctx.cache["last_search"] = (run, scorer)  # for a caller that plots or logs the search
    return Placement(np.asarray(run.result.best_pose[:3]), {"score": run.result.best_score,
                                                            "evaluations": int(len(run.result.scores)),
                                                            "search_seconds": run.result.seconds})


@register("mobipi")
def mobipi(ctx):
    return _search(ctx, ScoreConfig())


@register("mobipi_no_kid")
def mobipi_no_kid(ctx):
    return _search(ctx, ScoreConfig(use_kid=False))


@register("mobipi_no_kobj")
def mobipi_no_kobj(ctx):
    return _search(ctx, ScoreConfig(use_kobj=False))


@register("mobipi_no_kcol")
def mobipi_no_kcol(ctx):
    return _search(ctx, ScoreConfig(use_kcol=False))


@register("mobipi_cls")
def mobipi_cls(ctx):
    return _search(ctx, ScoreConfig(descriptor="cls"))


@register("mobipi_policy_encoder")
def mobipi_policy_encoder(ctx):
    from mobipi_pipeline.benchmark.policy_features import policy_features
    from mobipi_pipeline.features.bank import build_bank
    from mobipi_pipeline.policies.checkpoint import load_policy

    if "policy_features" not in ctx.cache:
        feats = policy_features(load_policy(ctx.policy_checkpoint, task=ctx.task))
        dim = min(128, feats.channels)
        ctx.cache["policy_features"] = feats
        ctx.cache["policy_bank"] = build_bank(ctx.bank_frames, feats, ctx.task, ctx.bank.phrases[0], dim=dim,
                                              demo_names=ctx.bank.demo_names[ctx.bank.recorded_views()],
                                              target_masks=ctx.bank.target_masks[ctx.bank.recorded_views()])
    return _search(ctx, ScoreConfig(), dino=ctx.cache["policy_features"], bank=ctx.cache["policy_bank"])


@register("policy_default")
def policy_default(ctx):
    from mobipi_pipeline.sim.tasks import training_base_pose

    return Placement(training_base_pose(ctx.spec, ctx.task), {"oracle": True})


@register("policy_perturb_5cm")
def policy_perturb_5cm(ctx):
    from mobipi_pipeline.sim.tasks import training_base_pose

    rng = np.random.default_rng([int(ctx.seed), 0x5C])
    p = training_base_pose(ctx.spec, ctx.task).copy()
    p[:2] += rng.normal(0.0, 0.05, 2)
    return Placement(p, {"oracle": True})


def target_centre(ctx) -> np.ndarray:
    """xy centre of the task's target fixture as the renderer knows it (the splat: its label channel)."""
    return _renderer(ctx).target_xy(ctx.spec.targets[ctx.task])


@register("nav_to_object")
def nav_to_object(ctx):
    c = target_centre(ctx)
    angles = np.radians(np.arange(0, 360, 5))
    occ = ctx.occupancy
    for r in NAV_STANDOFF:
        x, y = c[0] + r * np.cos(angles), c[1] + r * np.sin(angles)
        yaw = np.arctan2(c[1] - y, c[0] - x)
        free = occ.is_free(x, y, yaw, margin=-0.05)
        if free.any():
            # among free poses at this stand-off, the one nearest the start (the robot comes from there)
            d = np.hypot(x - ctx.start_pose[0], y - ctx.start_pose[1])
            i = int(np.argmin(np.where(free, d, np.inf)))
            return Placement(np.array([x[i], y[i], yaw[i]]), {"standoff": r, "target_xy": c.tolist()})
    return Placement(np.array([c[0], c[1], 0.0]), {"standoff": None, "target_xy": c.tolist(), "no_free_pose": True})


@register("random_valid")
def random_valid(ctx):
    from mobipi_pipeline.score.kscore import PoseScorer
    from mobipi_pipeline.search.bayes_opt import pose_bounds

    scorer = PoseScorer(ctx.bank, _renderer(ctx), ctx.dino, ctx.occupancy, ctx.start_pose, ctx.spec.targets[ctx.task],
                        config=ScoreConfig(kobj="visible"), floor_rect=ctx.occupancy.seen_floor)  # its checks only
    bounds = pose_bounds(ctx.occupancy.seen_floor, float(ctx.start_pose[2]))
    rng = np.random.default_rng([int(ctx.seed), 0x4A])
    lo, hi = bounds[:, 0], bounds[:, 1]
    for attempt in range(40):
        P = lo + rng.uniform(0, 1, (128, 3)) * (hi - lo)
        P = P[scorer.cheap_codes(P) == 0]
        if len(P):
            ok = np.nonzero(scorer.valid_codes(P) == 0)[0]
            if len(ok):
                return Placement(P[ok[0]], {"draws": (attempt + 1) * 128})
    return Placement(P[0] if len(P) else lo + (hi - lo) / 2, {"no_valid_pose": True})


@register("bc_with_nav")
def bc_with_nav(ctx):
    """No placement: the mobile policy starts where the robot stands."""
    return Placement(np.asarray(ctx.start_pose, float)[:3].copy(), {"mobile_policy": True})


# what each method is, as the report and its readers name it
METHOD_DEFINITIONS = {
    "mobipi": "Mobi-π: Bayesian optimisation of the base pose on K(p) = K_id (the view looks like the demos' "
              "first frames) × K_obj (the target is in view) × K_col (the base is collision-free), then "
              "navigation there and the policy",
    "policy_default": "the policy from its training pose in this room (the same base pose relative to the "
                      "target as in its demos): what the policy does where it is in distribution",
    "policy_perturb_5cm": "the training pose moved 5 cm in a seeded direction: how narrow the policy's basin is",
    "nav_to_object": "navigation to the nearest free pose facing the target, then the policy",
    "random_valid": "a random collision-free pose from which the target is in view, then the policy",
    "bc_with_nav": "a mobile policy (BC w/ Nav) that drives the base itself from the start pose",
    "mobipi_no_kid": "Mobi-π without K_id (the feature-bank term)",
    "mobipi_no_kobj": "Mobi-π without K_obj (the target-visibility term)",
    "mobipi_no_kcol": "Mobi-π without K_col (the collision term)",
    "mobipi_cls": "Mobi-π with K_id on DINO's class token instead of its dense features",
    "mobipi_policy_encoder": "Mobi-π with K_id on the policy's own image encoder instead of DINO",
}


def method_names(ablations: bool = True) -> list[str]:
    base = ["mobipi", "policy_default", "policy_perturb_5cm", "nav_to_object", "random_valid", "bc_with_nav"]
    return base + (list(ABLATIONS) if ablations else [])


def profile_methods(profile) -> list[str]:
    """The methods a profile's benchmark runs (``Profile.methods``; None = every one), or an InputError naming
    the first unknown one and the valid choices."""
    if profile.methods is None:
        return method_names()
    for m in profile.methods:
        if m not in METHODS:
            raise unknown_choice(f"placement method in profile {profile.name!r}", m, method_names())
    if not profile.methods:
        raise InputError(f"profile {profile.name!r} runs no placement method (methods is empty)")
    return list(profile.methods)


__all__ = ["METHODS", "METHOD_DEFINITIONS", "ABLATIONS", "SEARCH_METHODS", "POLICY_FREE_SEARCHES", "MOBILE_METHODS", "MethodContext", "Placement", "choose", "method_names", "profile_methods",
           "register"]
