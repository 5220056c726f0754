"""The unit ratios ``mobipi run --plan`` takes from here rather than from a reference run
(``mobipi_pipeline/plan_estimate.py``): a training step of each policy algorithm and size against the tiny
BeT's, a mobile (BC w/ Nav) demo against a static one, and a K(p) evaluation on simulator renders against one on
a splat's, all on this machine, each printed beside the figure the plan uses (its limit: the plan's estimate is
off by the ratio of the two).

    .venv/bin/python benchmarks/plan_units.py [--task close_door] [--steps 20] [--demos 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from harness import fail, markdown_table, scenes_or_exit


def _policy_step_seconds(algo: str, size: str, steps: int, demos: Path) -> float:
    import dataclasses

    from mobipi_pipeline.policies.config import preset
    from mobipi_pipeline.policies.data import load_training_data
    from mobipi_pipeline.policies.train import train_policy

    cfg = preset("bet" if algo == "bc_with_nav" else algo, size)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, steps=steps + 3))
    data = load_training_data(demos, cfg.encoder.cameras, mask=None)
    times = []
    train_policy(cfg, data, device="cpu", progress=False, on_step=lambda i, _: times.append(time.perf_counter()))
    return (times[-1] - times[2]) / (len(times) - 3)  # the first steps warm up


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="close_door")
    ap.add_argument("--steps", type=int, default=10, help="training steps timed per policy")
    ap.add_argument("--demos", type=int, default=2, help="demos of each kind timed")
    ap.add_argument("--sizes", nargs="+", default=["tiny", "small"], choices=["tiny", "small", "paper"],
                    help="policy size presets (paper: slow here)")
    args = ap.parse_args(argv)
    from mobipi_pipeline.profiles import ALL_TASKS

    if args.task not in ALL_TASKS:
        fail(f"--task {args.task!r}: not a task; valid: {', '.join(ALL_TASKS)}")
    if args.steps < 1 or args.demos < 1:
        fail(f"--steps {args.steps} / --demos {args.demos}: expected at least 1 each")
    if "tiny" not in args.sizes:
        fail(f"--sizes {' '.join(args.sizes)}: tiny is the unit the others are measured against")
    [spec] = scenes_or_exit(["train-0"])

    import torch

    from mobipi_pipeline import plan_estimate as pe
    from mobipi_pipeline.demos.dataset import write_dataset
    from mobipi_pipeline.demos.mimicgen import generate_demos
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy
    from mobipi_pipeline.scans.scan import capture_scan

    torch.set_num_threads(1)
    rows = []

    def row(*cells):
        rows.append(cells)
        print(" | ".join(str(c) for c in cells), flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        static = generate_demos(args.task, [spec], args.demos, seed=3, progress=False, max_attempts=4 * args.demos)
        write_dataset(tmp / "demos.hdf5", args.task, static.episodes)
        capture_scan(spec, tmp / "scan", positions=16, size=64, seed=0)
        write_occupancy(build_occupancy(read_scan(tmp / "scan")), tmp / "occ")
        mobile = generate_demos(args.task, [spec], args.demos, seed=3, progress=False, max_attempts=4 * args.demos,
                                occupancy={spec.key: str(tmp / "occ" / "occupancy.npz")})
        per = lambda r: r.seconds / max(1, r.successes)  # noqa: E731
        row("mobile / static demo", f"{per(mobile) / per(static):.2f} ({per(mobile):.1f} / {per(static):.1f} s)",
            f"{pe.NAV_DEMO_RATIO:.2f}")
        step = {}
        for size in args.sizes:
            for algo in ("bet", "diffusion"):
                step[algo, size] = _policy_step_seconds(algo, size, args.steps, tmp / "demos.hdf5")
                print(f"  {algo} {size}: {step[algo, size]:.4f} s a step", flush=True)
        for size in args.sizes:
            row(f"diffusion / BeT step ({size})", f"{step['diffusion', size] / step['bet', size]:.2f}",
                f"{pe.POLICY_STEP_RATIO['diffusion']:.2f}")
        for size, (smaller, used) in pe.SIZE_STEP_RATIO.items():
            if size in args.sizes and smaller in args.sizes:
                row(f"BeT {size} / {smaller} step", f"{step['bet', size] / step['bet', smaller]:.2f}", f"{used:.2f}")
        row("tiny BeT step (s)", f"{step['bet', 'tiny']:.4f}", f"{pe.CPU_2CORE.policy_step_s['tiny']:.4f} (its run's)")
    print(f"unit ratios on this machine (1 torch thread; {args.demos} demos of {args.task}, {args.steps} steps):")
    print("\n".join(markdown_table(["unit", "measured", "the plan's"], rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
