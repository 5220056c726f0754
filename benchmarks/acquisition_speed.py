"""The search's acquisition, one call at a time: seconds per forward + backward of ``CachedQUCB`` (qUCB, q = 5,
128 Sobol samples, 4 restarts as ``optimize_acqf`` calls it, or the 256 raw samples forward only) with the
closed-form gradient against autograd, by conditioning-set size, on the CPU and on CUDA when present. Each
device also checks that the two gradients agree.

    .venv/bin/python benchmarks/acquisition_speed.py [--points 256 512 756] [--devices cpu cuda] [--calls 300]

The paper-budget search conditions its GP on 256 initial poses plus every BO observation (up to 500), so one
search sees 256-756 points. ``search_speed.py --bo-only`` times the whole BO loop.

The limit each call is measured against: its two largest products alone, (20 x n) @ (n x n) for the 4 x 5
candidates against the training side's L^-T, once in the forward and once in the backward (the (1,280 x n) @
(n x n) product for the raw samples).
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def _gp(n: int, device: str):
    import torch
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize

    g = torch.Generator().manual_seed(n)
    X = torch.rand(n, 3, generator=g, dtype=torch.float64)
    Y = torch.exp(-((X - 0.4) ** 2).sum(-1, keepdim=True) / 0.02) + 0.1 * torch.sin(9 * X[:, :1])
    gp = SingleTaskGP(X.to(device), Y.to(device), outcome_transform=Standardize(m=1))
    gp.covar_module.lengthscale = torch.tensor([[0.08, 0.1, 0.2]], dtype=torch.float64, device=device)
    gp.likelihood.noise = torch.tensor([1e-4], dtype=torch.float64, device=device)
    return gp.eval()


def _per_call(fn, calls: int, sync) -> float:
    for _ in range(5):
        fn()
    sync()
    t = time.perf_counter()
    for _ in range(calls):
        fn()
    sync()
    return (time.perf_counter() - t) / calls * 1e3


def gemm_floor_ms(n: int, rows: int, products: int, device: str, calls: int = 50) -> float:
    """Milliseconds of ``products`` float64 (rows x n) @ (n x n) matrix products: the floor of one call."""
    import torch

    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    g = torch.Generator().manual_seed(n)
    A = torch.rand(rows, n, generator=g, dtype=torch.float64).to(device)
    B = torch.rand(n, n, generator=g, dtype=torch.float64).to(device)

    def prods():
        for _ in range(products):
            A @ B

    return _per_call(prods, calls, sync)


def call_ms(n: int, device: str, calls: int = 100) -> tuple[float, float]:
    """(ms per 4 x q=5 forward + backward, ms per 256 x q=5 forward) of ``CachedQUCB`` at ``n`` points."""
    import torch

    from mobipi_pipeline.search.cached_qucb import CachedQUCB

    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    acq = CachedQUCB(_gp(n, device), beta=1.96 ** 2, q=5, samples=128, seed=0)
    g = torch.Generator().manual_seed(1)
    x = torch.rand(4, 5, 3, generator=g, dtype=torch.float64).to(device).requires_grad_(True)
    X256 = torch.rand(256, 5, 3, generator=g, dtype=torch.float64).to(device)

    def step():
        x.grad = None
        acq(x).sum().backward()

    def raw():
        with torch.no_grad():
            acq(X256)

    return _per_call(step, calls, sync), _per_call(raw, max(calls // 10, 1), sync)


def main(argv=None) -> None:
    import torch

    from mobipi_pipeline.search.cached_qucb import CachedQUCB

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[256, 512, 756], help="GP conditioning-set sizes")
    ap.add_argument("--devices", nargs="+", choices=["cpu", "cuda"], default=None)
    ap.add_argument("--calls", type=int, default=300, help="timed calls per setting")
    args = ap.parse_args(argv)
    if min(args.points) < 2 or args.calls < 1:
        ap.error("--points must be >= 2 and --calls >= 1")
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    devices = args.devices or (["cpu"] + (["cuda"] if gpu else []))
    if "cuda" in devices and not gpu:
        raise SystemExit("--devices cuda: no CUDA device here")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, torch threads "
          f"{torch.get_num_threads()}, GPU: {gpu or 'none'}; torch {torch.__version__}")
    print("ms per call: 4 restarts x q=5 forward+backward (L-BFGS-B's calls), 256 x q=5 forward (raw samples)")
    for dev in devices:
        sync = torch.cuda.synchronize if dev == "cuda" else (lambda: None)
        for n in args.points:
            gp = _gp(n, dev)
            g = torch.Generator().manual_seed(1)
            X4 = torch.rand(4, 5, 3, generator=g, dtype=torch.float64).to(dev)
            X256 = torch.rand(256, 5, 3, generator=g, dtype=torch.float64).to(dev)
            row, grads = {}, {}
            for name, ag in (("closed form", False), ("autograd", True)):
                acq = CachedQUCB(gp, beta=1.96 ** 2, q=5, samples=128, seed=0, autograd=ag)
                x = X4.clone().requires_grad_(True)

                def step(acq=acq, x=x):
                    x.grad = None
                    acq(x).sum().backward()

                def raw(acq=acq):
                    with torch.no_grad():
                        acq(X256)

                row[name] = (_per_call(step, args.calls, sync), _per_call(raw, max(args.calls // 10, 1), sync))
                step()
                grads[name] = x.grad.detach().clone()
            err = float((grads["closed form"] - grads["autograd"]).abs().max() / grads["autograd"].abs().max())
            (c1, c2), (a1, a2) = row["closed form"], row["autograd"]
            f1, f2 = gemm_floor_ms(n, 20, 2, dev), gemm_floor_ms(n, 1280, 1, dev, calls=10)
            print(f"  {dev:4s} n={n:4d}: closed form {c1:6.3f} ms ({c2:6.2f} raw), autograd {a1:6.3f} ms "
                  f"({a2:6.2f} raw), gradients agree to {err:.1e} (relative); limit (its largest products alone) "
                  f"{f1:6.3f} ms ({f2:6.2f} raw): closed form at {f1 / c1:.2f} ({f2 / c2:.2f} raw) of it", flush=True)
            if not err < 1e-6:
                raise SystemExit(f"the closed-form gradient differs from autograd's on {dev} (n={n}): {err:.2e}")


if __name__ == "__main__":
    main()
