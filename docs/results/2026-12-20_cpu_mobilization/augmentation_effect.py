"""What the training-time image augmentations do to a policy's tolerance of base-pose error: for each
augmentation set, a BeT trained on the same demos, then the spatial-feasibility sweep (success under N(0,
sigma^2) base-pose noise at the training layouts' poses, the fit gamma and phi) and the success at the
training-relative pose of unseen test scenes, side by side.

    .venv/bin/python benchmarks/augmentation_effect.py --demos FILE.hdf5 [--sets crop crop,shift,color] \
        [--size tiny] [--steps 3000] [--sigmas 0 0.05 0.1 0.2] [--episodes 10] [--test-scenes test-0 ...]

The demos' task and training layouts come from the file (``mobipi demos generate``, the lake's
``mimicgen_demos``). The limit each row is measured against is the same policy's
success at sigma 0 (its own training pose).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> int:
    from mobipi_pipeline.demos.dataset import DemoDataset
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.evaluation.performance import measure_performance
    from mobipi_pipeline.policies.config import preset, with_augment, with_steps
    from mobipi_pipeline.policies.data import load_training_data
    from mobipi_pipeline.policies.pipeline import train_and_save
    from mobipi_pipeline.scene_registry import load_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=Path, required=True)
    ap.add_argument("--sets", nargs="+", default=["crop", "crop,shift,color"],
                    help="augmentation sets to compare, each a comma-separated list ('none' = no augmentation)")
    ap.add_argument("--size", default="tiny")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    ap.add_argument("--episodes", type=int, default=10, help="episodes per sigma")
    ap.add_argument("--test-scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--test-episodes", type=int, default=2, help="episodes per test scene")
    ap.add_argument("--horizon", type=int, default=500)
    ap.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 16)))
    ap.add_argument("--out", type=Path, default=None, help="write the table here (markdown)")
    a = ap.parse_args(argv)
    try:
        sets = [tuple(s for s in x.split(",") if s and s != "none") for x in a.sets]
        cfgs = [with_augment(with_steps(preset("bet", a.size), a.steps), s) for s in sets]  # names checked here
        with DemoDataset(a.demos) as ds:
            task = ds.task
            train_keys = sorted({str(ds.data[n].attrs.get("scene", "")) for n in ds.demo_names} - {""})
        train_specs = [load_scene(k) for k in train_keys]
        test_specs = [load_scene(k) for k in a.test_scenes]
    except InputError as e:
        print(e, file=sys.stderr)
        return 2
    if not train_specs:
        print(f"--demos: {a.demos} does not record its demos' scenes", file=sys.stderr)
        return 2
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus; {task}, demos from "
          f"{train_keys}, BeT {a.size} {a.steps} steps; sweep {a.sigmas} x {a.episodes}; test scenes "
          f"{a.test_scenes} x {a.test_episodes}; step limit {a.horizon}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for aug, cfg in zip(sets, cfgs):
            t = time.perf_counter()
            data = load_training_data(a.demos, cfg.encoder.cameras)
            ckpt = Path(tmp) / ("-".join(aug) or "none")
            s = train_and_save(cfg, data, ckpt, device="cpu", progress=False)
            _, summary, _ = measure_performance(ckpt, task, train_specs, test_specs, a.sigmas, a.episodes,
                                                a.test_episodes, seed=0, workers=a.workers, max_steps=a.horizon,
                                                progress=False)
            rows.append((aug, summary, s))
            print(f"  {','.join(aug) or 'none'}: trained in {s['seconds']:.0f} s (loss {s['loss_last']:.3f}), "
                  f"measured in {time.perf_counter() - t - s['seconds']:.0f} s", flush=True)
    head = ["augmentations"] + [f"sigma {x:g}" for x in a.sigmas] + ["gamma", "phi", "test scenes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for aug, summ, _ in rows:
        cells = [f"{r['successes']}/{r['episodes']}" for r in summ["sweep"]]
        fit = summ["fit"]
        test = f"{round(summ['success_test_scenes'] * summ['episodes_test_scenes'])}/{summ['episodes_test_scenes']}"
        lines.append("| " + " | ".join([",".join(aug) or "none", *cells,
                                        "—" if fit["gamma"] is None else f"{fit['gamma']:.1f}",
                                        "—" if fit["phi"] is None else f"{fit['phi']:.3f}", test]) + " |")
    md = "\n".join(lines) + "\n"
    print(md)
    if a.out:
        from mobipi_pipeline.io.data_lake import atomic_write_bytes

        atomic_write_bytes(a.out, md.encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
