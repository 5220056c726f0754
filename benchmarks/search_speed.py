"""Pose-search speed: K(p) evaluations per second at batch sizes 1, 64 and 512 (splat render + DINO + K_id for
the poses that pass the cheap checks) beside each stage alone, the pipelined scorer's chunks (``--pipeline``),
and the wall time of whole searches (the profile's budget, and with --paper the paper's 2,500 + 100 x 5). On
CUDA, last: the compiled DINO alone and in the whole scorer, and bf16 / compiled tokens and K_id against float32.

    .venv/bin/python benchmarks/search_speed.py [--scene test-1] [--task turn_on_stove] [--paper]
    .venv/bin/python benchmarks/search_speed.py --bo-only [--bo-iters 100] [--acquisitions qucb greedy_ucb]   # the BO loop alone
    .venv/bin/python benchmarks/search_speed.py --bo-only --bo-devices cpu --bo-seeds 0 1 2 --acq-maxiters none 20

``--bo-only`` times ``bayes_opt_search`` at the paper's budget with a closed-form score (a narrow peak and a
weaker second mode, zero elsewhere, like K(p)), so the GP and acquisition cost shows without rendering: on
CUDA when present and on the CPU.

Speed depends on the number of Gaussians, the render size and the bank size, not on how well the splat was
trained, so the splat here is initialised from a fresh scan's point cloud (no training) and the bank holds
``--bank`` copies of the scene's training-pose views (the paper's bank: 300 demos). Runs on the GPU
(gsplat, bf16 DINO) when CUDA is present, else on the CPU (torch rasteriser, fp32 DINO).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    from mobipi_pipeline.search.acquisitions import ACQUISITIONS

    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="test-1")
    ap.add_argument("--task", default="turn_on_stove")
    ap.add_argument("--scan-positions", type=int, default=60)
    ap.add_argument("--scan-size", type=int, default=128)
    ap.add_argument("--bank", type=int, default=300)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 512])
    ap.add_argument("--render-sizes", type=int, nargs="+", default=[224],
                    help="splat render sides to time (DINO still reads 224^2); whole searches use the first")
    ap.add_argument("--profile", default="smoke", help="profile whose search budget is timed")
    ap.add_argument("--paper", action="store_true", help="also time one paper-budget search (2,500 + 100 x 5)")
    ap.add_argument("--no-compile", action="store_true", help="on CUDA, skip timing the torch.compile'd DINO")
    ap.add_argument("--pipeline", type=int, nargs="*", default=None,
                    help="chunk sizes of the pipelined scorer to time at the largest batch (PoseScorer(pipeline=)); "
                         "default 64 128 256 on CUDA, none on the CPU")
    ap.add_argument("--gp-devices", nargs="+", choices=["cuda", "cpu"], default=None,
                    help="where the whole searches run the GP, each in turn (default: cuda when present, else cpu)")
    ap.add_argument("--bo-only", action="store_true", help="time the BO loop alone with a closed-form score")
    ap.add_argument("--bo-iters", type=int, default=100)
    ap.add_argument("--bo-devices", nargs="+", choices=["cuda", "cpu"], default=None,
                    help="where --bo-only runs the GP (default: cuda when present, then cpu)")
    ap.add_argument("--bo-seeds", type=int, nargs="+", default=[0], help="the --bo-only searches' seeds")
    ap.add_argument("--acquisitions", nargs="+", choices=ACQUISITIONS, default=list(ACQUISITIONS),
                    help="the batch acquisitions to time, each in turn (whole searches and --bo-only)")
    ap.add_argument("--acq-maxiters", nargs="+", default=[None], type=_maxiter,
                    help="--bo-only: L-BFGS-B iteration caps of the acquisition to compare ('none' = BoTorch's)")
    a = ap.parse_args()
    import numpy as np
    import torch

    if a.bo_only:
        return bo_only(a.bo_iters, a.bo_devices, a.bo_seeds, a.acq_maxiters, a.acquisitions)

    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.features.reset_view_bank import reset_view_bank
    from mobipi_pipeline.profiles import get_profile
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy
    from mobipi_pipeline.scans.scan import capture_scan
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.score.kscore import PoseScorer
    from mobipi_pipeline.score.renderers import SplatRenderer
    from mobipi_pipeline.search.pipeline import run_search
    from mobipi_pipeline.sim.start_poses import sample_start_pose
    from mobipi_pipeline.sim.tasks import training_base_pose
    from mobipi_pipeline.splats.model import init_params

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, GPU: {gpu or 'none'}")
    spec = load_scene(a.scene)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        capture_scan(spec, Path(tmp), a.scan_positions, a.scan_size, seed=0)
        scan = read_scan(Path(tmp))
        pts = dict(np.load(Path(tmp) / "points.npz"))
        occ = build_occupancy(scan)  # reads the scan's depth images: inside the temporary folder's lifetime
    params = {k: v.detach() for k, v in init_params(pts["xyz"], pts["rgb"], pts["label"], len(scan.label_names)).items()}
    print(f"scan {a.scan_positions * 4} views at {a.scan_size}^2 -> {len(pts['xyz'])} Gaussians "
          f"({time.perf_counter() - t:.0f} s)")
    dino = DenseDino(load_dinov2())
    bank = reset_view_bank([spec], a.task, dino, dim=128, phrase="bench", repeat=a.bank)
    start = sample_start_pose(spec, a.task, seed=0, episode=0)
    goal = training_base_pose(spec, a.task)

    def sync():
        if gpu:
            torch.cuda.synchronize()

    first = None  # the whole searches run on the first render size's scorer
    for size in a.render_sizes:
        renderer = SplatRenderer(params, scan.label_names, size=size)
        scorer = PoseScorer(bank, renderer, dino, occ, start, spec.targets[a.task], floor_rect=occ.seen_floor)
        first = first or scorer
        rng = np.random.default_rng(0)  # the same poses for every size
        print(f"\nK(p) evaluations/s (render {size}^2 x 2 cameras, bank {a.bank} x 2 cameras, backend "
              f"{renderer.device}),")
        print("every pose passing the cheap checks (so every one is rendered; the DINO share is the visible one):")
        near = goal + rng.normal(0, [0.3, 0.3, 0.3], size=(16 * max(a.batches), 3))
        near = near[scorer.cheap_codes(near) == 0]
        rates = {}
        for b in a.batches:
            rates[b], seen = evaluation_rate(scorer, near[np.arange(b) % len(near)], sync, gpu)
            print(f"  batch {b:4d}: {rates[b]:10.1f} evaluations/s ({seen:.0%} visible, DINO-scored)")
        split = max(a.batches) if gpu else min(max(a.batches), 64)  # the CPU rasteriser takes ~0.4 s a pose
        stages = stage_split(scorer, near[np.arange(split) % len(near)], sync, gpu)
        serial, overlapped = split / sum(stages.values()), split / max(stages.values())
        if split in rates:
            print(f"  limits at batch {split}: the stages one after another {serial:.1f} evaluations/s (measured "
                  f"{rates[split] / serial:.2f} of it); overlapped, the slowest stage alone {overlapped:.1f}/s "
                  f"({rates[split] / overlapped:.2f} of it)")
        chunks = a.pipeline if a.pipeline is not None else ([64, 128, 256] if gpu else [])
        if chunks and split in rates:
            print(f"  pipelined (the next chunk rendered while this one is in DINO), batch {split}:")
            for c in chunks:
                piped = PoseScorer(bank, renderer, dino, occ, start, spec.targets[a.task], floor_rect=occ.seen_floor,
                                   pipeline=c)
                r, _ = evaluation_rate(piped, near[np.arange(split) % len(near)], sync, gpu)
                print(f"    chunk {c:4d}: {r:10.1f} evaluations/s ({r / rates[split]:.2f} x the plain scorer; "
                      f"{r / overlapped:.2f} of the overlapped limit)")
    scorer = first
    prof = get_profile(a.profile)
    budgets = [(f"{prof.name} profile", prof.search_init, prof.search_iterations, prof.search_batch)]
    if a.paper:
        budgets.append(("paper budget", 2500, 100, 5))
    if a.gp_devices and "cuda" in a.gp_devices and not gpu:
        raise SystemExit("--gp-devices cuda: no CUDA device here")
    print("\nwhole searches (seed 0), per batch acquisition:")
    for acq in a.acquisitions:
        for dev in a.gp_devices or [None]:
            for label, n_init, iters, batch in budgets:
                t = time.perf_counter()
                run = run_search(scorer, spec, a.task, seed=0, method="bo", n_init=n_init, iterations=iters,
                                 batch=batch, plots=False, score_training_pose=False, gp_device=dev, acquisition=acq)
                sync()
                print(f"  {acq}, {label}{', GP on ' + dev if dev else ''}: {n_init} + {iters} x {batch} = "
                      f"{len(run.result.scores)} evaluations in {time.perf_counter() - t:.1f} s "
                      f"({_parts(run.result)})")
    if gpu and not a.no_compile:  # last: the compile takes the better part of a minute
        poses = near[np.arange(max(a.batches)) % len(near)]
        comp = dino_compiled(scorer, poses, sync)
        if comp is not None:
            print(f"  K(p) with the compiled DINO, batch {len(poses)}:")
            for c in [None] + list(a.pipeline if a.pipeline is not None else [128, 256]):
                sc = PoseScorer(scorer.bank, scorer.renderer, comp, occ, start, spec.targets[a.task],
                                floor_rect=occ.seen_floor, pipeline=c)
                r, _ = evaluation_rate(sc, poses, sync, gpu)
                print(f"    {'plain' if c is None else f'pipelined, chunk {c}':20s} {r:10.1f} evaluations/s")


def evaluation_rate(scorer, poses, sync, gpu: bool) -> tuple[float, float]:
    """K(p) evaluations/s of ``scorer`` on ``poses`` (after a warm-up call) and the share of them DINO-scored."""
    b = len(poses)
    scorer(poses[: min(b, 4)])
    sync()
    reps = max(1, min(20, 2048 // b)) if gpu else max(1, min(3, 64 // b))
    t = time.perf_counter()
    seen = 0
    for _ in range(reps):
        r = scorer(poses)
        seen += int((r.codes >= 0).sum())
    sync()
    return reps * b / (time.perf_counter() - t), seen / (reps * b)


def _parts(result) -> str:
    """The search's seconds by part, as ``bayes_opt_search`` counts them."""
    return ", ".join(f"{k.removeprefix('seconds_')} {v:.1f} s" for k, v in result.extra.items() if k.startswith("seconds_"))


def dino_compiled(scorer, poses, sync):
    """DINO through ``torch.compile`` (``DenseDino(torch_compile=True)``) against the eager model on the same
    views: the compile's own seconds, the time per batch after it, and the largest token difference. Returns the
    compiled ``DenseDino`` (None where the compile failed)."""
    from mobipi_pipeline.features.dense import DenseDino

    rgb, _, _ = scorer.renderer.render_target(poses, scorer.target)
    views = rgb.reshape(-1, *rgb.shape[2:])
    eager = scorer.dino
    comp = DenseDino(eager.model, device=eager.device, batch_size=eager.batch_size, torch_compile=True)
    print(f"  DINO on {len(views)} views, eager against torch.compile (inductor, dynamic batch):")
    sync()
    t = time.perf_counter()
    try:
        out_c = comp.tokens(views)
        comp.tokens(views[:6])  # a second batch size: must not recompile from scratch
    except Exception as e:  # noqa: BLE001 - a benchmark row, not a result: say why and go on
        print(f"    torch.compile failed: {type(e).__name__}: {str(e).splitlines()[0][:200]}")
        return None
    sync()
    print(f"    compile (first two calls)            {time.perf_counter() - t:9.1f} s")
    out_e = eager.tokens(views)
    for name, d in (("eager", eager), ("compiled", comp)):
        sync()
        t = time.perf_counter()
        for _ in range(5):
            d.tokens(views)
        sync()
        dt = (time.perf_counter() - t) / 5
        print(f"    {name:36s} {dt * 1e3:9.1f} ms  ({len(views) / dt:9.1f} views/s)")
    diff = (out_c - out_e).abs().max().item() / max(out_e.abs().max().item(), 1e-12)
    print(f"    largest token difference, relative to the largest token: {diff:.2e}")
    _against_fp32(scorer, rgb, {"bf16 eager": eager, "bf16 compiled": comp})
    return comp


def _against_fp32(scorer, rgb, models) -> None:
    """Tokens and K_id of each DenseDino in ``models`` against a float32 model on the same views (the first 64
    poses): the largest token difference relative to the largest token, and the largest K_id difference."""
    import torch

    from mobipi_pipeline.features.bank import k_id
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2

    rgb = rgb[:64]
    views = rgb.reshape(-1, *rgb.shape[2:])
    size = scorer.bank.dino_input_size
    ref = DenseDino(load_dinov2(), device=scorer.dino.device, dtype=torch.float32)
    t_ref = ref.tokens(views, input_size=size)
    k_ref = k_id(scorer.bank, t_ref.reshape(len(rgb), rgb.shape[1], -1, t_ref.shape[-1])[:, :, 1:], scorer.cfg.top_k)
    print(f"  against float32 DINO on {len(views)} views:")
    for name, m in models.items():
        t = m.tokens(views, input_size=size)
        kk = k_id(scorer.bank, t.reshape(len(rgb), rgb.shape[1], -1, t.shape[-1])[:, :, 1:], scorer.cfg.top_k)
        rel = (t - t_ref).abs().max().item() / max(t_ref.abs().max().item(), 1e-12)
        print(f"    {name:20s} tokens {rel:.2e} of the largest; K_id largest difference "
              f"{(kk - k_ref).abs().max().item():.2e} (K_id up to {k_ref.max().item():.3f})")


def stage_split(scorer, poses, sync, gpu: bool) -> dict[str, float]:
    """Where a batch's time goes: the splat render of the target channel, DINO on the rendered views, K_id.
    Returns each stage's seconds per batch."""
    import torch

    from mobipi_pipeline.features.bank import k_id

    reps = 5 if gpu else 1
    rgb, _, _ = scorer.renderer.render_target(poses, scorer.target)
    B, C = rgb.shape[:2]
    tok = scorer.descriptors(rgb)
    grid = scorer.place_ref.shape[-1] if scorer.placing else None
    stages = {"splat render (RGB + target label)": lambda: scorer.renderer.render_target(poses, scorer.target, grid),
              f"DINO on {B * C} views": lambda: scorer.descriptors(rgb),
              "K_id against the bank": lambda: k_id(scorer.bank, tok[:, :, 1:], scorer.cfg.top_k)}
    print(f"  time per stage at batch {B} (each alone, {reps} repetitions):")
    seconds = {}
    for name, fn in stages.items():
        sync()
        t = time.perf_counter()
        with torch.no_grad():
            for _ in range(reps):
                fn()
        sync()
        dt = (time.perf_counter() - t) / reps
        seconds[name] = dt
        print(f"    {name:36s} {dt * 1e3:9.1f} ms  ({B / dt:9.1f} poses/s)")
    return seconds


def _maxiter(text: str) -> int | None:
    if text.lower() == "none":
        return None
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer or 'none'")
    return int(text)


def bo_only(iterations: int, devices: list[str] | None = None, seeds=(0,), maxiters=(None,),
            acquisitions=("qucb", "greedy_ucb")) -> None:
    """The BO loop at the paper's budget on the closed-form score, per acquisition, device, cap and seed; beside
    each, its limit. qucb: the acquisition's own calls (every L-BFGS-B forward + backward and raw-sample
    forward it made, at the cost one such call takes alone at its conditioning-set size,
    ``acquisition_speed.call_ms``) plus the GP fits, i.e. the loop without BoTorch's optimiser around the
    acquisition. greedy_ucb: its candidates' kernel rows and variance product (the (c x n) @ (n x n) one) at
    each iteration's sizes, timed alone, plus the fits. A short search per acquisition and device runs first,
    untimed, so that no row pays the imports and first calls (on this machine's Python, ~5 s)."""
    import torch

    from acquisition_speed import call_ms
    from mobipi_pipeline.search import cached_qucb, greedy_ucb
    from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds
    from mobipi_pipeline.search.closed_form import FLOOR, START_YAW, narrow_peak_score as score

    bounds = pose_bounds(FLOOR, START_YAW)
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, torch threads "
          f"{torch.get_num_threads()}, GPU: {gpu or 'none'}")
    print(f"BO loop alone (closed-form score, best possible 1.0), 2500 + {iterations} x 5:")
    if devices and "cuda" in devices and not gpu:
        raise SystemExit("--bo-devices cuda: no CUDA device here")
    calls: list[tuple[int, int]] = []  # (candidate batches in the call, conditioning points)
    forward = cached_qucb.CachedQUCB.forward

    def counted(self, X):
        calls.append((X.shape[0] if X.dim() == 3 else 1, len(self._Xt)))
        return forward(self, X)

    cached_qucb.CachedQUCB.forward = counted
    proposals: list[tuple[int, int]] = []  # greedy_ucb: (candidates, conditioning points) per iteration
    propose = greedy_ucb.GreedyUCB.propose

    def counted_propose(self, C, q):
        proposals.append((len(C), len(self._X)))
        return propose(self, C, q)

    greedy_ucb.GreedyUCB.propose = counted_propose
    try:
        for acq in acquisitions:
            for dev in devices or (["cuda"] if gpu else []) + ["cpu"]:
                bayes_opt_search(score, bounds, 64, 2, 5, 99, gp_device=dev, acquisition=acq)  # warm-up, untimed
                for cap in maxiters if acq == "qucb" else [None]:
                    for seed in seeds:
                        calls.clear()
                        proposals.clear()
                        t = time.perf_counter()

                        def progress(it, best, t=t, dev=dev):  # a cut-off run still shows how far it got
                            if it % 20 == 0:
                                print(f"    {dev}: iteration {it} at {time.perf_counter() - t:.1f} s", flush=True)

                        r = bayes_opt_search(score, bounds, 2500, iterations, 5, seed, gp_device=dev,
                                             progress=progress, acq_maxiter=cap, acquisition=acq)
                        if dev == "cuda":
                            torch.cuda.synchronize()
                        wall = time.perf_counter() - t
                        cap_txt = f", L-BFGS-B cap {cap or 'none':>4}" if acq == "qucb" else ""
                        print(f"  {acq}, GP on {dev:4s}{cap_txt}, seed {seed}: {wall:6.1f} s, best score "
                              f"{r.best_score:.4f} ({_parts(r)})", flush=True)
                        if acq == "qucb":
                            made = list(calls)  # (the floor's own timing calls append to ``calls``)
                            floor = _acquisition_floor(made, dev, call_ms) + r.extra["seconds_fit"]
                            small = sum(1 for b, _ in made if b < 64)
                            what = (f"{small} L-BFGS-B calls and {len(made) - small} raw-sample calls of the "
                                    f"acquisition at their one-call cost")
                        else:
                            made = list(proposals)
                            floor = _greedy_floor(made, dev) + r.extra["seconds_fit"]
                            what = f"{len(made)} iterations' candidate kernel rows and variance product alone"
                        print(f"    limit: {what}, plus the fits: {floor:.1f} s (the loop at {floor / wall:.2f} "
                              f"of it)", flush=True)
    finally:
        cached_qucb.CachedQUCB.forward = forward
        greedy_ucb.GreedyUCB.propose = propose


def _greedy_floor(proposals, device: str, reps: int = 10) -> float:
    """Seconds of every iteration's two largest greedy_ucb operations alone: the candidates' kernel rows
    K(c, Xt) (float64) and the variance product K(c, Xt) @ L^-T (float32), timed at three conditioning-set sizes
    and interpolated linearly between them."""
    import numpy as np
    import torch

    if not proposals:
        return 0.0
    ns = np.array([n for _, n in proposals])
    c = int(np.median([c for c, _ in proposals]))
    grid = sorted({int(ns.min()), int(np.median(ns)), int(ns.max())})
    dev = torch.device(device)
    cost = []
    for n in grid:
        C = torch.rand(c, 3, dtype=torch.float64, device=dev)
        X = torch.rand(n, 3, dtype=torch.float64, device=dev)
        Lt = torch.triu(torch.rand(n, n, dtype=torch.float32, device=dev))

        def once():
            K = torch.exp(-0.5 * torch.cdist(C, X).square())
            return K.to(torch.float32) @ Lt

        once()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        for _ in range(reps):
            once()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        cost.append((time.perf_counter() - t) / reps)
    return float(np.interp(ns, grid, cost).sum())


def _acquisition_floor(calls, device: str, call_ms) -> float:
    """Seconds of ``calls`` (batches, points) at the one-call cost, measured at three conditioning-set sizes and
    interpolated linearly between them."""
    import numpy as np

    if not calls:
        return 0.0
    ns = np.array([n for _, n in calls])
    grid = sorted({int(ns.min()), int(np.median(ns)), int(ns.max())})
    cost = [call_ms(n, device, calls=30) for n in grid]           # (L-BFGS-B call ms, raw call ms)
    step = np.interp(ns, grid, [c[0] for c in cost])
    raw = np.interp(ns, grid, [c[1] for c in cost])
    big = np.array([b >= 64 for b, _ in calls])
    return float(np.where(big, raw, step).sum() / 1000.0)


if __name__ == "__main__":
    main()
