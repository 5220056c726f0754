"""Mobile evaluation of one task in one test scene: for every seed and episode a start pose (seeded by
(seed, episode), the same for every method), every method's chosen pose, then navigation + the policy.
Methods in ``MOBILE_METHODS`` (``bc_with_nav``) instead run their mobile policy from the start pose.
The policy-free searches' poses can be chosen ahead, in their own step (``search_placements``, the
``pose_optimisation_runs`` asset), and handed to the evaluation (``placements``)."""

from __future__ import annotations

import contextlib
import json
import time
from functools import partial
from pathlib import Path

import numpy as np

from mobipi_pipeline.benchmark.methods import (BC_NAV_HORIZON, METHODS, MOBILE_METHODS, POLICY_FREE_SEARCHES,
                                               SEARCH_METHODS, MethodContext, choose)
from mobipi_pipeline.errors import InputError, unknown_choice
from mobipi_pipeline.evaluation.rollout import Deferred, evaluate
from mobipi_pipeline.sim.start_poses import sample_start_pose


def step_limits(profile, task: str) -> dict:
    """The step limits of ``profile``'s evaluation episodes of ``task``: ``policy`` (the arm policy, from the
    task's horizon) and ``mobile`` (BC w/ Nav, from ``BC_NAV_HORIZON``), both scaled by the profile."""
    from mobipi_pipeline.sim.tasks import get_task

    return {"policy": profile.eval_horizon(get_task(task).horizon), "mobile": profile.eval_horizon(BC_NAV_HORIZON)}


def evaluation_seeds(task: str, scene: str, n: int) -> list[int]:
    """The evaluation seeds of the (task, scene) partition: ``n`` of them, from the partition key."""
    from mobipi_pipeline.seeds import partition_seed

    return [partition_seed("evaluation_runs", task, scene, str(i)) % 10_000 for i in range(n)]


def placement_key(seed: int, episode: int) -> str:
    """The key of one evaluation start pose in a placements file: "<seed>/<episode>"."""
    return f"{int(seed)}/{int(episode)}"


def profile_splat_dir(lake, profile, scene: str):
    """The scene's splat folder where ``profile`` scores on splats; None where it renders with the simulator."""
    return lake.require("scene_splats", scene, "splat.json").parent if profile.score_renderer == "splat" else None


@contextlib.contextmanager
def profile_renderer(profile, spec, task: str):
    """The score's view renderer for ``profile``'s searches of ``task`` in ``spec``: None for the splat (the
    methods load the scene's splat themselves), a ``SimRenderer`` of the scene's simulator, its env closed on
    exit, for ``score_renderer="simulator"``."""
    if profile.score_renderer != "simulator":
        yield None
        return
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = KitchenTaskEnv(spec, task, camera_names=[])
    try:
        env.reset_episode(0)
        yield SimRenderer(env, size=profile.score_render_size)
    finally:
        env.close()


def search_placements(task: str, spec, occupancy, splat_dir, bank, dino, methods, seeds, episodes: int,
                      search_budget, render_size: int = 224, renderer=None, log=print, on_search=None,
                      robot_layer: bool = False) -> dict:
    """The chosen poses of the policy-free search ``methods`` for every evaluation start pose, as
    ``{method: {placement_key: {"pose": [x, y, yaw], "score", "evaluations", "search_seconds"}}}``: what
    ``run_mobile_evaluation(placements=...)`` takes. ``on_search(method, seed, episode, SearchRun, scorer)``
    sees each search (for plots and tracking)."""
    for m in methods:
        if m not in POLICY_FREE_SEARCHES:
            raise unknown_choice("policy-free search method", m, POLICY_FREE_SEARCHES)
    cache: dict = {} if renderer is None else {"renderer": renderer}
    out: dict = {m: {} for m in methods}
    for seed in seeds:
        for e in range(episodes):
            start = sample_start_pose(spec, task, seed=int(seed), episode=e)
            for m in methods:
                ctx = MethodContext(task=task, spec=spec, start_pose=start, seed=int(seed) * 1000 + e,
                                    occupancy=occupancy, splat_dir=splat_dir, bank=bank, dino=dino,
                                    search_budget=search_budget, render_size=render_size,
                                    robot_layer=robot_layer, cache=cache)
                p = choose(m, ctx)
                out[m][placement_key(seed, e)] = {"pose": [float(v) for v in p.pose[:3]],
                                                  **{k: float(v) for k, v in p.info.items()}}
                log(f"{task} {spec.key} seed {seed} episode {e}: {m} -> {np.round(p.pose, 3).tolist()} "
                    f"(K {p.info['score']:.3f}, {p.info['search_seconds']:.1f} s)")
                if on_search is not None:
                    on_search(m, int(seed), e, *cache["last_search"])
    return out


def run_mobile_evaluation(task: str, spec, checkpoint, occupancy, occupancy_path, splat_dir, bank, bank_frames,
                          dino, methods, seeds, episodes: int, search_budget, workers: int = 1, render_size: int = 224,
                          max_steps: int | None = None, progress: bool = True, log=print,
                          mobile_checkpoint=None, mobile_max_steps: int | None = None,
                          renderer=None, placements: dict | None = None, robot_layer: bool = False) -> list[dict]:
    """Every (seed, episode, method) episode in one rollout pool. The search methods' poses are chosen
    (``Deferred``) while the pool already rolls out the other methods' episodes. Episodes stop at
    ``max_steps`` (default: the task's horizon), mobile methods' at ``mobile_max_steps`` (default: ``max_steps``,
    else ``BC_NAV_HORIZON``). ``renderer``: the methods' view renderer in place of the splat in ``splat_dir``
    (``score.renderers.SimRenderer``: the simulator itself, for proxies without a trained splat).
    ``placements``: poses chosen ahead (``search_placements``); a method and start pose found there is not
    searched again."""
    starts, chosen, ep_seeds, extra = [], [], [], []
    placements = placements or {}
    cache: dict = {} if renderer is None else {"renderer": renderer}

    def choice(m, start, seed, e):
        ctx = MethodContext(task=task, spec=spec, start_pose=start, seed=int(seed) * 1000 + e, occupancy=occupancy,
                            splat_dir=splat_dir, bank=bank, bank_frames=bank_frames, dino=dino,
                            policy_checkpoint=checkpoint, search_budget=search_budget, render_size=render_size,
                            robot_layer=robot_layer, cache=cache)
        t = time.perf_counter()
        p = choose(m, ctx)
        dt = time.perf_counter() - t
        log(f"{task} {spec.key} seed {seed} episode {e}: {m} -> {np.round(p.pose, 3).tolist()} ({dt:.1f} s)")
        return p.pose, {"choice_seconds": dt, "choice_score": float(p.info.get("score", np.nan))}

    for m in methods:  # an unknown name fails before any work (a deferred choice would fail late)
        if m not in METHODS:
            raise unknown_choice("placement method", m, METHODS)
    for seed in seeds:
        for e in range(episodes):
            start = sample_start_pose(spec, task, seed=int(seed), episode=e)
            for m in methods:
                more = {}
                ahead = placements.get(m, {}).get(placement_key(seed, e))
                if ahead is not None:
                    chosen.append(np.asarray(ahead["pose"], float))
                    more = {"choice_seconds": float(ahead.get("search_seconds", 0.0)),
                            "choice_score": float(ahead.get("score", np.nan)), "chosen_ahead": True}
                elif m in SEARCH_METHODS:
                    chosen.append(Deferred(partial(choice, m, start, seed, e)))
                else:
                    pose, more = choice(m, start, seed, e)
                    chosen.append(pose)
                starts.append(start)
                ep_seeds.append(int(seed) * 1000 + e)
                extra.append({"method": m, "eval_seed": int(seed), "eval_episode": e, **more})
    mobile = np.array([x["method"] in MOBILE_METHODS for x in extra], bool)
    if mobile.any() and mobile_checkpoint is None:
        raise InputError(f"methods {sorted({x['method'] for x in extra if x['method'] in MOBILE_METHODS})} need a "
                         "mobile policy checkpoint (bc_with_nav_policy)")
    # one pool for every episode: mobile ones stand at the start pose (no drive) and run their own policy
    records = evaluate([mobile_checkpoint if m else checkpoint for m in mobile], task, spec, chosen, ep_seeds,
                       workers=workers, max_steps=[(mobile_max_steps or max_steps or BC_NAV_HORIZON) if m else max_steps for m in mobile],
                       extra=extra, progress=progress, start_poses=[None if m else s for m, s in zip(mobile, starts)],
                       occupancy=str(occupancy_path))
    for r, m, s in zip(records, mobile, starts):
        if m:
            r.update(start_x=float(s[0]), start_y=float(s[1]), start_yaw=float(s[2]),
                     reached_x=r["final_base_x"], reached_y=r["final_base_y"], reached_yaw=r["final_base_yaw"])
    return records


def policy_label(meta: dict) -> str:
    """A checkpoint's policy in the report's words: "bet", "diffusion", or another library's ("robomimic BC-RNN,
    model_epoch_50.pth"; "lerobot ACT, checkpoint 000200", a LeRobot checkpoint by its step)."""
    if meta.get("peer") is None:
        return str(meta.get("algo", "policy"))
    source = Path(meta.get("source") or meta["file"])
    if source.name == "pretrained_model":  # lerobot-train's checkpoints/<step>/pretrained_model
        return f"{meta['algo']}, checkpoint {source.parent.name}"
    return f"{meta['algo']}, {source.name}"


def evaluate_partition(lake, profile, task: str, scene: str, methods, dino, workers: int, log=print) -> dict:
    """The ``evaluation_runs`` partition (task, scene) from the lake's inputs: every method's episodes, S_v and
    a summary, written atomically to ``evaluation_runs/<scene>/<task>/``. Returns the summary."""
    from mobipi_pipeline.seeds import partition_seed
    from mobipi_pipeline.evaluation.rollout import write_records
    from mobipi_pipeline.evaluation.visual_feasibility import visual_feasibility
    from mobipi_pipeline.features.bank import FeatureBank, demo_first_frames
    from mobipi_pipeline.scans.occupancy import OccupancyGrid
    from mobipi_pipeline.search.pipeline import SearchBudget
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    t0 = time.perf_counter()
    ckpt = lake.require(f"{profile.policy_algo}_policy", task, "checkpoint/policy.json").parent
    mobile = [m for m in methods if m in MOBILE_METHODS]
    mobile_ckpt = lake.require("bc_with_nav_policy", task, "checkpoint/policy.json").parent if mobile else None
    bank = FeatureBank.load(lake.require("dino_feature_banks", task, "bank.pt"))
    _, frames, _ = demo_first_frames(lake.require("mimicgen_demos", task, "demos.hdf5"))
    occ_path = lake.require("occupancy_maps", scene, "occupancy.npz")
    splat_dir = profile_splat_dir(lake, profile, scene)
    spec = SceneSpec.load(lake.require("kitchen_scenes", scene, "spec.json"))
    seeds = evaluation_seeds(task, scene, profile.eval_seeds)
    horizons = step_limits(profile, task)
    placements = None
    if any(m in POLICY_FREE_SEARCHES for m in methods):  # chosen ahead by pose_optimisation_runs
        placements = json.loads(lake.require("pose_optimisation_runs", f"{scene}|{task}", "placements.json").read_text())
        keys = [placement_key(sd, e) for sd in seeds for e in range(profile.eval_episodes)]
        missing = [m for m in methods if m in POLICY_FREE_SEARCHES and
                   any(k not in placements.get(m, {}) for k in keys)]
        if missing:
            raise InputError(f"pose_optimisation_runs {scene}|{task} has no placements of {missing} for every start "
                             "pose: rematerialise it")
    with profile_renderer(profile, spec, task) as renderer:
        records = run_mobile_evaluation(task, spec, ckpt, OccupancyGrid.from_npz(occ_path), occ_path, splat_dir, bank,
                                        frames, dino, list(methods), seeds, profile.eval_episodes,
                                        SearchBudget.of(profile), workers=workers,
                                        render_size=profile.score_render_size, log=log, mobile_checkpoint=mobile_ckpt,
                                        max_steps=horizons["policy"], mobile_max_steps=horizons["mobile"],
                                        placements=placements, robot_layer=profile.score_robot_layer,
                                        renderer=renderer)
    from mobipi_pipeline.policies.checkpoint import read_policy_meta

    label = policy_label(read_policy_meta(ckpt))
    mobile_label = policy_label(read_policy_meta(mobile_ckpt)) if mobile else None
    for r in records:  # which policy acted: the report names it beside its task
        r["policy"] = mobile_label if r["method"] in MOBILE_METHODS else label
    s_v = visual_feasibility(spec, task, seed=partition_seed("visual_feasibility", task, scene))
    by_method: dict = {}
    for r in records:
        by_method.setdefault(r["method"], []).append(r["success"])
    summary = {"task": task, "scene": scene, "renderer": profile.score_renderer, "seeds": seeds,
               "episodes_per_seed": profile.eval_episodes, "max_steps": horizons,
               "success": {m: float(np.mean(v)) for m, v in by_method.items()},
               "episodes": {m: len(v) for m, v in by_method.items()}, "visual_feasibility": s_v,
               "unreachable": int(sum(r.get("nav_unreachable", False) for r in records)),
               "nav_collisions": int(sum(bool(r.get("nav_collision", False)) for r in records)),
               "seconds": round(time.perf_counter() - t0, 1)}
    with lake.writing("evaluation_runs", f"{scene}|{task}") as tmp:
        write_records(records, tmp / "records.parquet")
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
