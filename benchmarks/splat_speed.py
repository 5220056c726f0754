"""Splat speed: training time for K steps on a scan (GPU: gsplat; CPU: the torch rasteriser), batched render
throughput at 224^2 for 1, 16, 64, 256 cameras, and the torch rasteriser's time per 128^2 view.

A training run's limit, printed beside it: the same number of steps of the rasteriser alone (one training view
rendered and a plain sum backpropagated, at the trained splat's Gaussian count), without the losses, the
optimiser or densification.

    python benchmarks/splat_speed.py --scan DIR [--steps 7000,30000] [--backend auto]

``--cpu-kernels SPLAT``: on the CPU only, the compiled projection and compositing against the torch ops (its
limit: the reference path they replace) on a trained splat folder and its scan: one training view's forward + backward at the
scan's size and a search's batch of 16 views at 112 px (no gradient), the two paths alternating, ``--reps``
rounds, on torch's thread count.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scan", required=True)
    ap.add_argument("--steps", default="7000,30000")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--cpu-views", type=int, default=5)
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    ap.add_argument("--cpu-kernels", metavar="SPLAT", default=None,
                    help="a splat folder: time the CPU's compiled kernels against the torch ops on it, then stop")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    if args.cpu_kernels:
        return compare_cpu_kernels(args.scan, args.cpu_kernels, args.reps)
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, render
    from mobipi_pipeline.splats.rasterizer_torch import rasterization as torch_rast
    from mobipi_pipeline.splats.trainer import train_splat

    scan = read_scan(args.scan)
    pts = dict(np.load(f"{args.scan}/points.npz"))
    rast, backend = get_rasterizer(args.backend)
    dev = "cuda" if backend == "gsplat" else "cpu"
    name = torch.cuda.get_device_name(0) if dev == "cuda" else "cpu"
    print(f"scan {args.scan}: {len(scan)} views at {scan.size[0]}^2, {len(pts['xyz'])} init points; backend {backend} on {name}")
    figures = {"device": name, "backend": backend, "views": len(scan), "size": scan.size[0], "train": []}
    params = None
    for steps in [int(s) for s in args.steps.split(",")]:
        res = train_splat(scan, pts, steps=steps, seed=0, backend=args.backend)
        params = res.params
        row = {"steps": steps, "seconds": round(res.seconds, 1), "gaussians": res.n_gaussians,
               "heldout_psnr": round(res.heldout["psnr"], 2), "heldout_ssim": round(res.heldout["ssim"], 3),
               "depth_l1_m": round(res.heldout["depth_l1_m"], 3), "init_psnr": round(res.init_heldout["psnr"], 2)}
        row["limit_seconds"] = round(steps * raster_step_seconds(params, scan, rast, dev), 1)
        figures["train"].append(row)
        print(json.dumps(row), flush=True)
        print(f"  limit: {steps} rasteriser forward + backward steps alone take {row['limit_seconds']} s; the training "
              f"run is at {row['limit_seconds'] / max(row['seconds'], 1e-9):.2f} of it", flush=True)
    vm_all = torch.tensor(gl_c2w_to_viewmat(scan.c2w), dtype=torch.float32, device=dev)
    K224 = torch.tensor(scan.K * (224 / scan.size[0]), dtype=torch.float32, device=dev)
    K224[2, 2] = 1.0
    figures["render_224_ms_per_view"] = {}
    with torch.no_grad():
        for with_labels in (False, True):
            key = "rgb+depth+labels" if with_labels else "rgb+depth"
            figures["render_224_ms_per_view"][key] = {}
            for C in (1, 16, 64, 256):
                idx = torch.arange(C, device=dev) % len(scan)
                vm = vm_all[idx]
                Ks = K224.expand(C, 3, 3).contiguous()
                for _ in range(3):
                    render(params, vm, Ks, 224, 224, rast, with_labels=with_labels)
                if dev == "cuda":
                    torch.cuda.synchronize()
                reps = 10 if dev == "cuda" else 1
                t = time.perf_counter()
                for _ in range(reps):
                    render(params, vm, Ks, 224, 224, rast, with_labels=with_labels)
                if dev == "cuda":
                    torch.cuda.synchronize()
                ms = (time.perf_counter() - t) / reps / C * 1000
                figures["render_224_ms_per_view"][key][C] = round(ms, 4)
                print(f"batched render 224^2 {key}, {C:3d} cameras: {ms:.4f} ms/view ({len(params['means'])} Gaussians)",
                      flush=True)
                if dev == "cpu" and C >= 16:
                    break
    with torch.no_grad():
        cpu_params = {k: v.detach().cpu() for k, v in params.items()}
        K128 = torch.tensor(scan.K * (128 / scan.size[0]), dtype=torch.float32)
        K128[2, 2] = 1.0
        t = time.perf_counter()
        for i in range(args.cpu_views):
            render(cpu_params, vm_all[i:i + 1].cpu(), K128[None], 128, 128, torch_rast)
        ms = (time.perf_counter() - t) / args.cpu_views * 1000
        figures["torch_rasteriser_128_ms_per_view"] = round(ms, 1)
        print(f"torch rasteriser on CPU, 128^2: {ms:.1f} ms/view ({len(params['means'])} Gaussians)")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(figures, f, indent=2)


def compare_cpu_kernels(scan_dir: str, splat_dir: str, reps: int) -> None:
    import functools
    from pathlib import Path

    from harness import fail

    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.splats.model import gl_c2w_to_viewmat, load_splat, render
    from mobipi_pipeline.splats.rasterizer_torch import rasterization

    if not Path(scan_dir, "transforms.json").is_file():
        fail(f"--scan: {scan_dir} is not a scan folder (no transforms.json)")
    try:
        params, _ = load_splat(Path(splat_dir))
    except InputError as e:
        fail(f"--cpu-kernels: {e}")
    scan = read_scan(scan_dir)
    vm = torch.tensor(gl_c2w_to_viewmat(scan.c2w), dtype=torch.float32)
    K = torch.tensor(scan.K, dtype=torch.float32)
    K112 = K.clone()
    K112[:2] *= 112 / scan.size[0]
    n = min(16, len(scan))
    print(f"splat {splat_dir}: {len(params['means'])} Gaussians; scan {scan_dir}: {scan.size[0]}^2; "
          f"torch threads {torch.get_num_threads()}")
    times = {"dense": {"train_step": [], "search_batch": []}, "compiled": {"train_step": [], "search_batch": []}}
    for r in range(reps + 1):  # the first round warms both paths (numba's cache, allocators) and is not counted
        for mode in ("dense", "compiled"):
            rast = functools.partial(rasterization, compositing=mode)
            step = raster_step_seconds(params, scan, rast, "cpu")
            t = time.perf_counter()
            with torch.no_grad():
                render(params, vm[:n], K112[None].expand(n, 3, 3), 112, 112, rast, label_subset=[1])
            batch = time.perf_counter() - t
            if r:
                times[mode]["train_step"].append(step)
                times[mode]["search_batch"].append(batch)
    for what, label in (("train_step", f"one training view {scan.size[0]}^2, forward + backward"),
                        ("search_batch", f"{n} views at 112^2, no gradient")):
        d, c = (np.median(times[m][what]) for m in ("dense", "compiled"))
        print(f"{label}: compiled {c:.3f} s, torch ops {d:.3f} s (the limit they replace): {c / d:.2f} of it "
              f"(medians of {reps})")


def raster_step_seconds(params, scan, rast, dev: str, reps: int = 20) -> float:
    """Seconds of one training view rendered at the scan's size and a sum backpropagated to the Gaussians."""
    from mobipi_pipeline.splats.model import gl_c2w_to_viewmat, render

    leaf = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
    vm = torch.tensor(gl_c2w_to_viewmat(scan.c2w[:1]), dtype=torch.float32, device=dev)
    K = torch.tensor(scan.K, dtype=torch.float32, device=dev)[None]
    w, h = scan.size
    reps = reps if dev == "cuda" else 2

    def step():
        out, d, _, _, _ = render(leaf, vm, K, w, h, rast)
        (out.sum() + d.sum()).backward()

    step()
    if dev == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(reps):
        step()
    if dev == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - t) / reps


if __name__ == "__main__":
    main()
