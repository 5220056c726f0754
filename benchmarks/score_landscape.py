"""The score K(p) on a fine grid around a scene's training-relative pose, with simulator renders in place of the
splats (or, with ``--splats``, the splats' own renders): how far from the pose the policy was trained at the score peaks, at the scale a policy's tolerance is
measured in (centimetres, degrees). Offsets are in the training pose's own frame (forward = towards the target,
left, yaw); the cone and collision checks are off (``cone_half_angle_deg`` 180, ``use_kcol`` False), so every
grid pose is rendered and scored, with K_obj as configured.

    python benchmarks/score_landscape.py --bank FILE.pt --task close_door --scenes test-0 test-1 \
        [--step-cm 2] [--step-deg 2] [--half 4] [--render-size 112] [--splats DIR [--robot]] [--out FILE.md]
        [--save FILE.npz]

``--splats DIR``: score renders of each scene's splat, ``DIR/<scene>/`` (a lake's ``scene_splats``), instead of
the simulator's; the same grid and bank then show what the reconstruction moves (splat render against
simulator render). ``--robot`` composites the robot's arm onto those renders (``score/robot_layer.py``), as
the simulator's renders and the demos' frames show it.

For each scene it prints K at the training pose, the grid's maximum and where it lies, and the maximum of K
averaged over each pose's 3 x 3 x 3 neighbourhood (a smoothed peak: where a search that favours broad peaks
would stand). ``--out`` writes the same as a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from harness import bank_or_exit, fail, markdown_table, scenes_or_exit


def grid_offsets(half: int, step_cm: float, step_deg: float) -> np.ndarray:
    """(n, 3) offsets (forward m, left m, yaw rad) on a (2 half + 1)^3 grid, index order forward, left, yaw."""
    r = np.arange(-half, half + 1)
    f, s, y = np.meshgrid(r * step_cm / 100, r * step_cm / 100, np.radians(r * step_deg), indexing="ij")
    return np.stack([f.ravel(), s.ravel(), y.ravel()], axis=1)


def poses_from_offsets(pose, offsets: np.ndarray) -> np.ndarray:
    """World poses of ``offsets`` (forward, left, yaw) taken in the frame of ``pose`` (x, y, yaw)."""
    from mobipi_pipeline.sim.geometry import local_to_world_xy

    x, y, yaw = np.asarray(pose, float)
    return np.column_stack([local_to_world_xy((x, y), yaw, offsets[:, :2]), yaw + offsets[:, 2]])


def neighbourhood_mean(k: np.ndarray) -> np.ndarray:
    """Mean of each cell's 3 x 3 x 3 neighbourhood in a cubic grid (edges: the cells that exist)."""
    pad = np.pad(k, 1, constant_values=np.nan)
    n = k.shape[0]
    stack = [pad[i:i + n, j:j + n, l:l + n] for i in range(3) for j in range(3) for l in range(3)]
    return np.nanmean(np.stack(stack), axis=0)


def peak(k: np.ndarray, offsets: np.ndarray) -> tuple[float, np.ndarray]:
    i = int(np.nanargmax(k))
    return float(k.ravel()[i]), offsets[i]


def describe(o: np.ndarray) -> str:
    return f"{100 * o[0]:+.0f} / {100 * o[1]:+.0f} cm, {np.degrees(o[2]):+.0f} deg ({100 * np.hypot(o[0], o[1]):.1f} cm)"


def main(argv=None):
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
    from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
    from mobipi_pipeline.score.renderers import SimRenderer, SplatRenderer
    from mobipi_pipeline.score.robot_layer import robot_layer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import training_base_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bank", type=Path, required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--scenes", nargs="+", default=[f"test-{i}" for i in range(5)])
    ap.add_argument("--step-cm", type=float, default=2.0)
    ap.add_argument("--step-deg", type=float, default=2.0)
    ap.add_argument("--half", type=int, default=4, help="grid cells each side of the training pose, per axis")
    ap.add_argument("--render-size", type=int, default=112)
    ap.add_argument("--kobj", choices=["visible", "placement"], default=None, help="override ScoreConfig.kobj")
    ap.add_argument("--splats", type=Path, default=None,
                    help="score each scene's splat, DIR/<scene>/ (scene_splats), instead of simulator renders")
    ap.add_argument("--robot", action="store_true",
                    help="with --splats: the robot's arm composited onto the splat's renders (score/robot_layer.py)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--save", type=Path, default=None, help="also write every scene's grid of K (npz)")
    a = ap.parse_args(argv)
    for flag, v in (("--step-cm", a.step_cm), ("--step-deg", a.step_deg), ("--half", a.half),
                    ("--render-size", a.render_size)):
        if v <= 0:
            fail(f"{flag}: expected a number > 0, got {v}")
    bank = bank_or_exit(a.bank, a.task)
    specs = scenes_or_exit(a.scenes)
    if a.robot and a.splats is None:
        fail("--robot composites the arm onto splat renders: it needs --splats (simulator renders show the robot)")
    if a.splats is not None:
        for key in a.scenes:
            if not (a.splats / key / "splat.json").is_file():
                fail(f"--splats: {a.splats / key} is not a splat folder (no splat.json)")
    cfg = dataclasses.replace(ScoreConfig(), cone_half_angle_deg=180.0, use_kcol=False)
    if a.kobj is not None:
        cfg = dataclasses.replace(cfg, kobj=a.kobj)
    dino = DenseDino(load_dinov2())
    offsets = grid_offsets(a.half, a.step_cm, a.step_deg)
    n = 2 * a.half + 1
    centre = len(offsets) // 2
    rows, grids = [], {}
    for key, spec in zip(a.scenes, specs):
        t = time.perf_counter()
        occ = quick_occupancy(spec)[0]
        env = KitchenTaskEnv(spec, a.task, camera_names=[])
        env.reset_episode(0)
        g = np.asarray(training_base_pose(spec, a.task), float)
        poses = poses_from_offsets(g, offsets)
        start = poses_from_offsets(g, np.array([[-1.0, 0.0, 0.0]]))[0]  # behind it, facing it (cone off anyway)
        if a.splats is not None:
            layer = robot_layer(a.task, a.render_size) if a.robot else None
            renderer = SplatRenderer.from_folder(a.splats / key, size=a.render_size, robot_layer=layer)
        else:
            renderer = SimRenderer(env, size=a.render_size)
        scorer = PoseScorer(bank, renderer, dino, occ, start, spec.targets[a.task], config=cfg, floor_rect=occ.seen_floor)
        k = np.concatenate([scorer(poses[i:i + 64]).scores for i in range(0, len(poses), 64)])
        env.close()
        grids[key] = k.reshape(n, n, n)
        kmax, omax = peak(k, offsets)
        smooth = neighbourhood_mean(k.reshape(n, n, n)).ravel()
        _, osm = peak(smooth, offsets)
        # where K is within 0.01 of its maximum: how wide the top of the peak is
        near = offsets[k >= kmax - 0.01]
        rows.append((key, float(k[centre]), kmax, omax, osm, len(near)))
        print(f"{a.task} {key}: K at the training pose {k[centre]:.3f}; max {kmax:.3f} at {describe(omax)}; "
              f"smoothed max at {describe(osm)}; {len(near)} of {len(k)} poses within 0.01 of the max; "
              f"{time.perf_counter() - t:.0f} s", flush=True)
    med = np.median([100 * np.hypot(r[3][0], r[3][1]) for r in rows])
    med_sm = np.median([100 * np.hypot(r[4][0], r[4][1]) for r in rows])
    md = [f"{a.task}: K on a {n}^3 grid around the training-relative pose (steps {a.step_cm:g} cm, {a.step_deg:g} "
          f"deg; forward / left / yaw), {('splat + robot layer' if a.robot else 'splat') if a.splats else 'simulator'} renders {a.render_size} px, K_obj {cfg.kobj}, cone and K_col off\n"]
    md += markdown_table(["scene", "K at the pose", "max K", "max at (fwd / left, yaw)", "smoothed max at",
                          "poses within 0.01"],
                         ([r[0], f"{r[1]:.3f}", f"{r[2]:.3f}", describe(r[3]), describe(r[4]), r[5]] for r in rows))
    md.append(f"\nmedian distance of the max from the pose: {med:.1f} cm; of the smoothed max: {med_sm:.1f} cm\n")
    print("\n".join(md))
    if a.out:
        atomic_write_bytes(a.out, "\n".join(md).encode())
    if a.save:
        import io

        buf = io.BytesIO()
        np.savez(buf, offsets=offsets.reshape(n, n, n, 3), **grids)
        atomic_write_bytes(a.save, buf.getvalue())


if __name__ == "__main__":
    main()
