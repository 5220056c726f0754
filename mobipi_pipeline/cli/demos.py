"""``mobipi demos``: generate, validate and export demonstration datasets."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.cli import checks
from mobipi_pipeline.errors import InputError


def add_parsers(sub, parser_class) -> None:
    demos = sub.add_parser("demos", help="generate, validate and export demonstration datasets")
    dsub = demos.add_subparsers(dest="action", parser_class=parser_class)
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


def cmd_demos(args) -> int:
    from mobipi_pipeline.sim.tasks import TASKS

    if args.action == "generate":
        from mobipi_pipeline import scene_registry

        checks.choice("task", args.task, TASKS)
        checks.at_least("--num", args.num, 1)
        checks.within("--noise", args.noise, 0.0, 0.5)
        checks.at_least("--workers", args.workers, 1)
        out = checks.suffix("--out", args.out, ".hdf5", ".h5")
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


COMMANDS = {"demos": cmd_demos}
