"""``mobipi scenes`` (list, add) and ``mobipi scene`` (render, write): the kitchens."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.cli import checks
from mobipi_pipeline.errors import InputError, unknown_choice


def add_parsers(sub, parser_class) -> None:
    scenes = sub.add_parser("scenes", help="list or add kitchen scenes")
    ssub = scenes.add_subparsers(dest="action", parser_class=parser_class)
    ssub.add_parser("list", help="print the scene keys (canonical, then user-added)")
    add = ssub.add_parser("add", help="register a procedural scene (layout seed, style seed) as a new partition")
    add.add_argument("--layout-seed", type=int, required=True)
    add.add_argument("--style-seed", type=int, required=True)
    add.add_argument("--key", default=None, help="scene key (default proc-l<L>-s<S>)")

    scene = sub.add_parser("scene", help="render or write one kitchen")
    scsub = scene.add_subparsers(dest="action", parser_class=parser_class)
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


def cmd_scenes(args) -> int:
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


def cmd_scene(args) -> int:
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
        checks.within("--size", args.size, 16, 2048, "pixels")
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


COMMANDS = {"scenes": cmd_scenes, "scene": cmd_scene}
