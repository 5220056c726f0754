"""The ``mobipi`` command line: what a user does outside the Dagster UI.

Bad input (unknown task, scene, camera, profile; malformed files) prints one line naming the input and the
valid choices, exits with code 2 and writes nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mobipi_pipeline.errors import InputError, StepFailed, unknown_choice
from mobipi_pipeline.profiles import profile_choices


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own usage dump is noise here)
        print(f"mobipi: error: {message} (see 'mobipi --help')", file=sys.stderr)
        raise SystemExit(2)


def _add_profile(p):
    p.add_argument("--profile", default=None, help=f"run profile: {profile_choices()}; or $MOBIPI_PROFILE")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="mobipi", description="Mobi-pi policy mobilization pipeline")
    _add_profile(ap)
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)

    scenes = sub.add_parser("scenes", help="list or add kitchen scenes")
    ssub = scenes.add_subparsers(dest="action", parser_class=_Parser)
    ssub.add_parser("list", help="print the scene keys (canonical, then user-added)")
    add = ssub.add_parser("add", help="register a procedural scene (layout seed, style seed) as a new partition")
    add.add_argument("--layout-seed", type=int, required=True)
    add.add_argument("--style-seed", type=int, required=True)
    add.add_argument("--key", default=None, help="scene key (default proc-l<L>-s<S>)")

    scene = sub.add_parser("scene", help="render or write one kitchen")
    scsub = scene.add_subparsers(dest="action", parser_class=_Parser)
    r = scsub.add_parser("render", help="render one camera of a scene with the robot at a task's training pose")
    r.add_argument("--scene", required=True)
    r.add_argument("--task", default="close_door")
    r.add_argument("--camera", default="agentview_right",
                   help="agentview_left, agentview_right, robot0_eye_in_hand or topdown")
    r.add_argument("--size", type=int, default=128)
    r.add_argument("--out", required=True, help="PNG file to write")
    w = scsub.add_parser("write", help="write a scene's spec, MJCF and images into a folder")
    w.add_argument("--scene", required=True)
    w.add_argument("--out", required=True)

    demos = sub.add_parser("demos", help="generate, validate and export demonstration datasets")
    dsub = demos.add_subparsers(dest="action", parser_class=_Parser)
    g = dsub.add_parser("generate", help="MimicGen-style demos of a task in one scene (fresh style per demo)")
    g.add_argument("--task", required=True)
    g.add_argument("--scene", required=True, help="scene key (a training scene, e.g. train-0)")
    g.add_argument("--num", type=int, required=True)
    g.add_argument("--out", required=True, help="HDF5 file to write")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--workers", type=int, default=1)
    g.add_argument("--noise", type=float, default=0.05, help="action noise (std, normalised units)")
    v = dsub.add_parser("validate", help="check a dataset file and print its summary")
    v.add_argument("file")
    e = dsub.add_parser("export-lerobot", help="export a dataset to the LeRobotDataset v3 layout")
    e.add_argument("file")
    e.add_argument("out_dir")
    e.add_argument("--quat", choices=("hemisphere", "recorded"), default="hemisphere",
                   help="end-effector quaternion sign: on the reset orientation's hemisphere (continuous, as the "
                        "project's policies see it) or as recorded (w >= 0, flips x and y)")
    sc = sub.add_parser("scan", help="seeded RGB-D + label scan of a scene (nerfstudio-style folder)")
    sc.add_argument("--scene", required=True)
    sc.add_argument("--views", type=int, required=True, help="number of views (4 per base position)")
    sc.add_argument("--size", type=int, default=256, help="image side in pixels")
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--heading", default="fixtures",
                    help="how each position's cameras turn: fixtures (towards a fixture, the default) or random "
                         "(the reference's)")
    sc.add_argument("--tasks", nargs="*", default=[],
                    help="scan the room as these tasks' episodes find it (their targets open); default: at rest")
    sc.add_argument("--out", required=True)

    sp = sub.add_parser("splat", help="train or render a 3D Gaussian splat")
    spsub = sp.add_subparsers(dest="action", parser_class=_Parser)
    tr = spsub.add_parser("train", help="train a labelled splat from a scan folder; prints held-out PSNR")
    tr.add_argument("--scan", required=True)
    tr.add_argument("--steps", type=int, required=True)
    tr.add_argument("--out", required=True)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--backend", default="auto", help="auto (gsplat with CUDA, else torch), gsplat or torch")
    tr.add_argument("--max-points", type=int, default=None, help="subsample the initial cloud to this many points")
    rd = spsub.add_parser("render", help="render a base camera's view of a splat at a base pose")
    rd.add_argument("--splat", required=True)
    rd.add_argument("--pose", type=float, nargs=3, required=True, metavar=("X", "Y", "YAW"))
    rd.add_argument("--camera", default="agentview_right", help="agentview_left or agentview_right")
    rd.add_argument("--size", type=int, default=224)
    rd.add_argument("--out", required=True)

    from mobipi_pipeline.cli_dagster import add_dagster_parsers

    add_dagster_parsers(sub, _Parser)
    from mobipi_pipeline.cli_policy import add_policy_parser

    add_policy_parser(sub, _Parser)
    from mobipi_pipeline.cli_search import add_search_parsers

    add_search_parsers(sub, _Parser)
    from mobipi_pipeline.cli_stack import add_stack_parser

    add_stack_parser(sub, _Parser)

    oc = sub.add_parser("occupancy", help="2-D occupancy grid from a scan folder")
    oc.add_argument("--scan", required=True)
    oc.add_argument("--out", required=True)
    return ap


def _cmd_scan(args) -> int:
    from mobipi_pipeline import scene_registry
    from mobipi_pipeline.io.data_lake import atomic_output_dir
    from mobipi_pipeline.profiles import ALL_TASKS
    from mobipi_pipeline.scans.scan import capture_scan
    from mobipi_pipeline.scans.scan_poses import HEADINGS
    from mobipi_pipeline.sim.footprint import tasks_fixture_state

    if args.heading not in HEADINGS:
        raise unknown_choice("--heading", args.heading, HEADINGS)
    for t in args.tasks:
        if t not in ALL_TASKS:
            raise unknown_choice("--tasks", t, ALL_TASKS)
    if args.views < 4 or args.views % 4:
        raise InputError(f"--views must be a positive multiple of 4 (4 cameras per position), got {args.views}")
    if not (16 <= args.size <= 2048):
        raise InputError(f"--size must be between 16 and 2048 pixels, got {args.size}")
    spec = scene_registry.load_scene(args.scene)
    with atomic_output_dir(args.out) as tmp:
        m = capture_scan(spec, tmp, args.views // 4, args.size, args.seed, progress=True, heading=args.heading,
                         fixture_state=tasks_fixture_state(spec, args.tasks) or None)
    print(f"wrote scan of {spec.key}: {m['views']} views at {args.size}^2, {m['points']} cloud points -> {args.out}")
    return 0


def _cmd_splat(args) -> int:
    from mobipi_pipeline.io.data_lake import atomic_output_dir

    if args.action == "train":
        from mobipi_pipeline.scans.nerfstudio_format import read_scan
        from mobipi_pipeline.splats.pipeline import train_from_scan

        if args.steps < 1:
            raise InputError(f"--steps must be at least 1, got {args.steps}")
        if args.backend not in ("auto", "gsplat", "torch"):
            raise unknown_choice("backend", args.backend, ("auto", "gsplat", "torch"))
        read_scan(args.scan)  # validate before anything is written
        with atomic_output_dir(args.out) as tmp:
            meta = train_from_scan(Path(args.scan), tmp, args.steps, args.seed, args.backend, args.max_points, progress=True)
        h = meta["heldout"]
        print(f"held-out PSNR {h['psnr']:.2f} dB (init {meta['init_heldout']['psnr']:.2f}), SSIM {h['ssim']:.3f}, "
              f"depth L1 {h['depth_l1_m']:.3f} m; {meta['gaussians']} Gaussians, {meta['backend']}, "
              f"{meta['seconds']:.0f} s -> {args.out}")
        return 0
    if args.action == "render":
        import numpy as np
        import torch

        from mobipi_pipeline.io.data_lake import atomic_write_bytes
        from mobipi_pipeline.sim.camera_rig import BASE_CAMERA_RIG, FOVY_DEG, base_cameras_c2w
        from mobipi_pipeline.sim.scene_artifacts import png_bytes
        from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, load_splat, render

        if args.camera not in BASE_CAMERA_RIG:
            raise unknown_choice("camera", args.camera, BASE_CAMERA_RIG)
        if Path(args.out).suffix.lower() != ".png":
            raise InputError(f"--out {args.out!r} must be a .png file")
        params, meta = load_splat(Path(args.splat))
        rasterize, used = get_rasterizer("auto")
        dev = "cuda" if used == "gsplat" else "cpu"
        c2w = base_cameras_c2w(np.asarray([args.pose]), args.camera)
        f = args.size / (2 * np.tan(np.radians(FOVY_DEG) / 2))
        K = torch.tensor([[[f, 0, args.size / 2], [0, f, args.size / 2], [0, 0, 1]]], dtype=torch.float32, device=dev)
        vm = torch.tensor(gl_c2w_to_viewmat(c2w), dtype=torch.float32, device=dev)
        with torch.no_grad():
            rgb, _, _, _, _ = render({k: v.to(dev) for k, v in params.items()}, vm, K, args.size, args.size, rasterize,
                                     with_labels=False, background=meta.get("background", 1.0))
        img = (rgb[0].clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)
        atomic_write_bytes(Path(args.out).resolve(), png_bytes(img))
        print(f"wrote {args.out} ({args.size}x{args.size}, {args.camera} at {tuple(args.pose)}, {used})")
        return 0
    raise InputError("splat needs an action: train or render")


def _cmd_occupancy(args) -> int:
    from mobipi_pipeline.io.data_lake import atomic_output_dir
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy

    grid = build_occupancy(read_scan(args.scan, check_images=False))
    with atomic_output_dir(args.out) as tmp:
        meta = write_occupancy(grid, tmp)
    print(f"wrote occupancy {meta['shape'][1]}x{meta['shape'][0]} cells at {meta['resolution']} m, "
          f"{meta['occupied_fraction']:.1%} occupied -> {args.out}")
    return 0


def _cmd_scenes(args) -> int:
    from mobipi_pipeline import scene_registry

    if args.action == "list":
        for k in scene_registry.scene_keys():
            print(k)
        return 0
    if args.action == "add":
        key = scene_registry.add_scene(args.layout_seed, args.style_seed, args.key)
        scene_registry.load_scene(key)  # builds: proves the seeds give a valid kitchen
        print(f"added scene {key} to {scene_registry.scenes_file()}")
        return 0
    raise InputError("scenes needs an action: list or add")


def _cmd_scene(args) -> int:
    from mobipi_pipeline import scene_registry
    from mobipi_pipeline.sim.tasks import TASKS

    if args.action not in ("render", "write"):
        raise InputError("scene needs an action: render or write")
    if args.action == "render":  # validate every input before the simulator is imported or anything is written
        from mobipi_pipeline.sim.cameras import CAMERAS

        if args.task not in TASKS:
            raise unknown_choice("task", args.task, TASKS)
        if args.camera not in CAMERAS:
            raise unknown_choice("camera", args.camera, CAMERAS)
        if not (16 <= args.size <= 2048):
            raise InputError(f"--size must be between 16 and 2048 pixels, got {args.size}")
        if Path(args.out).suffix.lower() != ".png":
            raise InputError(f"--out {args.out!r} must be a .png file")
    spec = scene_registry.load_scene(args.scene)
    if args.action == "write":
        from mobipi_pipeline.io.data_lake import atomic_output_dir
        from mobipi_pipeline.sim.scene_artifacts import write_scene

        with atomic_output_dir(args.out) as tmp:
            write_scene(spec, tmp)
        print(f"wrote scene {spec.key} to {Path(args.out).resolve()}")
        return 0
    out = Path(args.out)
    from mobipi_pipeline.io.data_lake import atomic_write_bytes
    from mobipi_pipeline.sim.scene_artifacts import png_bytes, render_task_view

    view, env = render_task_view(spec, args.task, args.camera, args.size)
    px = int((view.labels == env.target_label()).sum())
    env.close()
    atomic_write_bytes(out.resolve(), png_bytes(view.rgb))
    print(f"wrote {out} ({args.size}x{args.size}, {args.camera}, scene {spec.key}, task {args.task}, "
          f"target pixels {px})")
    return 0


def _cmd_demos(args) -> int:
    from mobipi_pipeline.sim.tasks import TASKS

    if args.action == "generate":
        from mobipi_pipeline import scene_registry

        if args.task not in TASKS:
            raise unknown_choice("task", args.task, TASKS)
        if args.num < 1:
            raise InputError(f"--num must be at least 1, got {args.num}")
        if not (0.0 <= args.noise <= 0.5):
            raise InputError(f"--noise must be in [0, 0.5], got {args.noise}")
        if args.workers < 1:
            raise InputError(f"--workers must be at least 1, got {args.workers}")
        out = Path(args.out)
        if out.suffix.lower() not in (".hdf5", ".h5"):
            raise InputError(f"--out {args.out!r} must end in .hdf5")
        spec = scene_registry.load_scene(args.scene)
        from mobipi_pipeline.demos.dataset import write_dataset
        from mobipi_pipeline.demos.mimicgen import generate_demos

        rep = generate_demos(args.task, [spec], args.num, seed=args.seed, workers=args.workers, action_noise=args.noise)
        if not rep.episodes:
            raise InputError(f"no successful demo in {rep.attempts} attempts; nothing written")
        write_dataset(out, args.task, rep.episodes, extra_attrs={"seed": args.seed})
        rate = args.workers * rep.seconds / 3600.0
        print(f"wrote {len(rep.episodes)} demos to {out} ({rep.attempts} attempts, success rate "
              f"{rep.success_rate:.0%}, {rep.seconds:.0f} s, {len(rep.episodes) / rate:.0f} demos per core-hour)")
        return 0
    if args.action == "validate":
        from mobipi_pipeline.demos.dataset import DemoDataset

        with DemoDataset(args.file) as ds:
            scenes = {}
            for n in ds.demo_names:
                s = ds.data[n].attrs.get("scene", "?")
                scenes[s] = scenes.get(s, 0) + 1
            print(f"{args.file}: valid; task {ds.task}, {len(ds)} demos, {int(ds.data.attrs['total'])} steps, "
                  f"per scene {scenes}")
        return 0
    if args.action == "export-lerobot":
        from mobipi_pipeline.demos.lerobot_export import export_lerobot

        info = export_lerobot(args.file, args.out_dir, quat=args.quat)
        print(f"exported {info['total_episodes']} episodes, {info['total_frames']} frames to {args.out_dir}")
        return 0
    raise InputError("demos needs an action: generate, validate or export-lerobot")


def _cmd_policy(args) -> int:
    from mobipi_pipeline.cli_policy import cmd_policy

    return cmd_policy(args)


def _cmd_bank(args) -> int:
    from mobipi_pipeline.cli_search import cmd_bank

    return cmd_bank(args)


def _cmd_search(args) -> int:
    from mobipi_pipeline.cli_search import cmd_search

    return cmd_search(args)


def _cmd_stack(args) -> int:
    from mobipi_pipeline.cli_stack import cmd_stack

    return cmd_stack(args)


def _cmd_dagster(args) -> int:
    from mobipi_pipeline import cli_dagster

    return {"run": cli_dagster.cmd_run, "materialize": cli_dagster.cmd_materialize,
            "home": cli_dagster.cmd_home}[args.command](args)


# (command, action) -> (argument, is a folder): every output path is checked before any work starts
OUTPUTS = {("scene", "render"): ("out", False), ("scene", "write"): ("out", True),
           ("demos", "generate"): ("out", False), ("demos", "export-lerobot"): ("out_dir", True),
           ("scan", None): ("out", True), ("splat", "train"): ("out", True), ("splat", "render"): ("out", False),
           ("occupancy", None): ("out", True), ("policy", "train"): ("out", True), ("policy", "eval"): ("out", False),
           ("bank", "build"): ("out", False), ("search", None): ("map", False)}


def _check_outputs(args) -> None:
    from mobipi_pipeline.io.data_lake import check_writable

    spec = OUTPUTS.get((args.command, getattr(args, "action", None)))
    value = getattr(args, spec[0], None) if spec else None
    if value:
        check_writable(value, "--" + spec[0].replace("_", "-") if spec[0] != "out_dir" else "out_dir",
                       folder=spec[1])


def main(argv: list[str] | None = None) -> int:
    from mobipi_pipeline.process_control import terminate_interrupts

    ap = build_parser()
    args = ap.parse_args(argv)
    if argv is None:  # the command itself, not a call from Python: SIGTERM stops it as Ctrl-C does
        terminate_interrupts()
    try:
        from mobipi_pipeline.environment_check import check_environment
        from mobipi_pipeline.profiles import get_profile

        check_environment(servers=args.command in ("run", "materialize", "home"))
        if args.profile:
            os.environ["MOBIPI_PROFILE"] = get_profile(args.profile).name
        elif os.environ.get("MOBIPI_PROFILE"):  # every command refuses an unknown one, not only those that read it
            try:
                get_profile()
            except InputError as e:
                raise InputError(f"MOBIPI_PROFILE: {e}") from None
        _check_outputs(args)
        commands = {"scenes": _cmd_scenes, "scene": _cmd_scene, "demos": _cmd_demos, "scan": _cmd_scan,
                    "splat": _cmd_splat, "occupancy": _cmd_occupancy, "policy": _cmd_policy,
                    "bank": _cmd_bank, "search": _cmd_search,
                    "run": _cmd_dagster, "materialize": _cmd_dagster, "home": _cmd_dagster,
                    "stack": _cmd_stack}
        if args.command not in commands:
            ap.print_help()
            return 2
        return commands[args.command](args)
    except InputError as e:
        print(f"mobipi: error: {e}", file=sys.stderr)
        return 2
    except StepFailed as e:
        print(f"mobipi: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # Dagster's check of the home's dagster.yaml against its schema: one line, not 87
        from mobipi_pipeline.io.storage_errors import storage_error_line

        refused = storage_error_line(e)  # a write the storage refused where no place caught it
        if refused is not None:
            print(f"mobipi: error: {refused}", file=sys.stderr)
            return 2
        if type(e).__name__ != "DagsterInvalidConfigError":
            raise
        lines = [line.strip() for line in str(e).splitlines() if line.strip().startswith("Error 1:")]
        first = (lines[0] if lines else str(e).splitlines()[0]).removeprefix("Error 1: ").split(" Expected:")[0]
        home = os.environ.get("DAGSTER_HOME", "the Dagster home")
        print(f"mobipi: error: {home}/dagster.yaml: {first}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from mobipi_pipeline.process_control import stop_reason

        name, code = stop_reason()
        more = "; finished steps are kept (a rerun resumes), unfinished runs are marked failed" \
            if args.command in ("run", "materialize") else "; nothing was written"
        print(f"mobipi: stopped by {name}{more}", file=sys.stderr)
        return code


if __name__ == "__main__":
    raise SystemExit(main())
