"""K_col's occupancy grid against MuJoCo's contacts, per scene and per arm band: how often the grid's footprint
check agrees with the simulator on random poses whose base box is free (so the tucked arm's band decides), and
whether every task's training-relative pose passes K_col (as the scorer checks it, collision margin -5 cm).

    MUJOCO_GL=egl .venv/bin/python benchmarks/kcol_agreement.py [--scenes train-0 test-0 ...] \
        [--arm-z-min 1.0 1.245] [--poses 600] [--out FILE.md]

Each scene is scanned as ``benchmarks/search_fidelity.py`` scans it (``quick_occupancy``: 40 positions, 96^2), with the fixtures in their
scanned (closed) state; the ground truth is ``KitchenTaskEnv.base_pose_collides`` at the reset arm pose.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from harness import fail, scenes_or_exit

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> None:
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.kscore import ScoreConfig
    from mobipi_pipeline.sim.footprint import ARM_Z_MIN, inside_floor
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import TASKS, training_base_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=[f"{s}-{i}" for s in ("train", "test") for i in range(5)])
    ap.add_argument("--arm-z-min", type=float, nargs="+", default=[1.0, ARM_Z_MIN],
                    help="lower edges of the arm band to compare (m)")
    ap.add_argument("--poses", type=int, default=600, help="random base-free poses per scene")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.poses < 1:
        fail(f"--poses: must be >= 1, got {a.poses}")
    margin = ScoreConfig().collision_margin
    bands = list(dict.fromkeys(a.arm_z_min))
    counts = {b: np.zeros(3, int) for b in bands}      # agree, free on the grid but colliding, flagged but free
    passed = {b: np.zeros(len(TASKS), int) for b in bands}
    specs = scenes_or_exit(a.scenes)  # every key checked before the first scan
    lines = []
    for key, spec in zip(a.scenes, specs):
        grids = dict(zip(bands, quick_occupancy(spec, arm_z_mins=tuple(bands))))
        env = KitchenTaskEnv(spec, "close_door", camera_names=[], has_offscreen_renderer=False)
        env.reset_episode(0)
        env.set_fixture_state({j.name: j.closed for f in spec.fixtures for j in f.joints})  # the scanned state
        rng = np.random.default_rng(0)
        P = rng.uniform([0, 0, -np.pi], [spec.width, spec.depth, np.pi], (20 * a.poses, 3))
        g0 = grids[bands[0]]
        P = P[g0.is_free(P[:, 0], P[:, 1], P[:, 2], arm=False) & inside_floor(spec, P)][: a.poses]
        truth = np.array([not env.base_pose_collides(p) for p in P])
        env.close()
        train = np.stack([training_base_pose(spec, t) for t in TASKS])
        row = f"{key}: {len(P)} base-free poses ({truth.mean():.1%} free in MuJoCo)"
        for b, g in grids.items():
            f = g.is_free(P[:, 0], P[:, 1], P[:, 2])
            counts[b] += [(f == truth).sum(), (f & ~truth).sum(), (~f & truth).sum()]
            ok = g.is_free(train[:, 0], train[:, 1], train[:, 2], margin=margin)
            passed[b] += ok
            row += f"; band from {b} m: agree {(f == truth).mean():.1%}, training poses failing K_col " \
                   f"{[t for t, o in zip(TASKS, ok) if not o] or 'none'}"
        print(row, flush=True)
        lines.append(row)
    n_scenes = len(a.scenes)
    md = ["| arm band from | agreement with MuJoCo | free on the grid, colliding | flagged, free | "
          + " | ".join(f"{t}: training pose passes" for t in TASKS) + " |",
          "|---|---|---|---|" + "---|" * len(TASKS)]
    for b in bands:
        c = counts[b]
        md.append(f"| {b} m | {c[0] / max(c.sum(), 1):.2%} of {c.sum()} | {c[1]} | {c[2]} | "
                  + " | ".join(f"{int(v)} of {n_scenes}" for v in passed[b]) + " |")
    text = "\n".join(md) + "\n\n" + "\n".join(f"- {ln}" for ln in lines) + "\n"
    print("\n" + text)
    if a.out:
        atomic_write_bytes(a.out, text.encode())


if __name__ == "__main__":
    main()
