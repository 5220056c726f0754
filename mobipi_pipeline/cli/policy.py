"""``mobipi policy train|eval``: train a BeT or Diffusion policy from a demo file; evaluate a checkpoint."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.cli import checks
from mobipi_pipeline.errors import InputError, unknown_choice


def add_parsers(sub, parser_class) -> None:
    pol = sub.add_parser("policy", help="train or evaluate a manipulation policy")
    psub = pol.add_subparsers(dest="action", parser_class=parser_class)
    t = psub.add_parser("train", help="train a policy from a demo dataset; logs losses to MLflow")
    t.add_argument("--algo", required=True, help="bet or diffusion")
    t.add_argument("--demos", required=True, help="demo dataset (.hdf5)")
    t.add_argument("--out", required=True, help="checkpoint folder to write")
    t.add_argument("--steps", type=int, default=None, help="training steps (default: the size preset's)")
    t.add_argument("--size", default=None, help="size preset: tiny, small, paper (default: the profile's)")
    t.add_argument("--device", default="auto", help="auto, cpu or cuda")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--augment", nargs="*", default=None, metavar="NAME",
                   help="training-time image augmentations, any of crop, shift, color (default: the size preset's; "
                        "none: no name)")
    t.add_argument("--color-jitter", type=float, default=None, help="strength of the 'color' augmentation")
    t.add_argument("--shift-pad", type=int, default=None, help="pixels of the 'shift' augmentation")
    t.add_argument("--no-mlflow", action="store_true", help="do not log to MLflow")
    e = psub.add_parser("eval", help="roll a checkpoint out in a scene; prints the success rate, writes records")
    e.add_argument("--checkpoint", required=True,
                   help="a checkpoint folder (`mobipi policy train`), a robomimic .pth (robomimic's train script) "
                        "or a LeRobot pretrained_model folder (lerobot-train)")
    e.add_argument("--task", required=True)
    e.add_argument("--scene", required=True)
    e.add_argument("--episodes", type=int, required=True)
    e.add_argument("--perturb", type=float, default=0.0, metavar="SIGMA",
                   help="std of N(0, sigma^2) noise on the training-relative pose's x, y (m) and yaw (rad)")
    e.add_argument("--seed", type=int, default=0, help="first episode seed (episode i uses seed + i)")
    e.add_argument("--workers", type=int, default=1)
    e.add_argument("--max-steps", type=int, default=None, help="episode horizon (default: the task's, 500)")
    e.add_argument("--out", default=None, help="records .parquet (default: <checkpoint>/eval/<scene>_s<sigma>.parquet)")
    e.add_argument("--videos", default=None, help="folder for one mp4 per episode")


def cmd_policy(args) -> int:
    if args.action == "train":
        return _train(args)
    if args.action == "eval":
        return _eval(args)
    raise InputError("policy needs an action: train or eval")


def _train(args) -> int:
    from mobipi_pipeline.policies.config import ALGOS, preset, with_augment, with_steps
    from mobipi_pipeline.profiles import get_profile

    if args.algo not in ALGOS:
        raise unknown_choice("policy algorithm", args.algo, ALGOS)
    if args.device not in ("auto", "cpu", "cuda"):
        raise unknown_choice("device", args.device, ("auto", "cpu", "cuda"))
    size = args.size or get_profile().policy_size
    cfg = with_steps(preset(args.algo, size), args.steps)
    if args.augment is not None or args.color_jitter is not None or args.shift_pad is not None:
        aug = cfg.encoder.augment if args.augment is None else args.augment
        cfg = with_augment(cfg, aug, args.color_jitter, args.shift_pad)  # checked before any data is read
    import dataclasses

    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, seed=int(args.seed)))
    from mobipi_pipeline.policies.data import load_training_data
    from mobipi_pipeline.policies.pipeline import train_and_save

    data = load_training_data(args.demos, cfg.encoder.cameras)  # validates the file first
    run_ctx = None
    if not args.no_mlflow:
        from mobipi_pipeline.resources.mlflow_tracking import MlflowTracking

        tracking = MlflowTracking()
        run_ctx = tracking.start_run("policies", f"{args.algo}-{data.task}", tags={"source": "cli"})
    if run_ctx is None:
        summary = train_and_save(cfg, data, args.out, args.device)
    else:
        import mlflow

        from mobipi_pipeline.resources.mlflow_tracking import StepMetricLogger

        with run_ctx as run:
            logger = StepMetricLogger(run)
            summary = train_and_save(cfg, data, args.out, args.device, on_step=logger)
            logger.flush()
            mlflow.log_params({"algo": args.algo, "task": data.task, "size": size, "steps": cfg.train.steps,
                               "augment": ",".join(cfg.encoder.augment) or "none",
                               "demos": len(data.demo_names), "dataset": str(args.demos)})
            mlflow.log_metrics({k: v for k, v in summary.items() if isinstance(v, (int, float))})
        print(f"MLflow: run {run.info.run_id} in {tracking.resolved_uri()}; in the UI: {tracking.run_url(run)}")
    print(f"trained {args.algo} for {data.task}: {summary['steps']} steps in {summary['seconds']:.0f} s "
          f"({summary['steps_per_second']:.1f} steps/s, {summary['device']}), loss {summary['loss_first']:.4f} -> "
          f"{summary['loss_last']:.4f}; {len(data.demo_names)} demos -> {args.out}")
    return 0


def _eval(args) -> int:
    from mobipi_pipeline import scene_registry
    from mobipi_pipeline.evaluation.feasibility import perturbed_poses
    from mobipi_pipeline.evaluation.rollout import evaluate, write_records
    from mobipi_pipeline.policies.checkpoint import check_task, read_policy_meta
    from mobipi_pipeline.sim.tasks import TASKS, training_base_pose

    checks.choice("task", args.task, TASKS)
    checks.at_least("--episodes", args.episodes, 1)
    checks.within("--perturb", args.perturb, 0.0, 1.0)
    checks.at_least("--workers", args.workers, 1)
    meta = read_policy_meta(args.checkpoint)
    check_task(args.checkpoint, meta, args.task)
    ck = Path(args.checkpoint)
    name = f"{args.scene}_s{args.perturb:g}.parquet"  # beside a checkpoint file (a robomimic .pth): <stem>_<name>
    out = Path(args.out) if args.out else (ck / "eval" / name if ck.is_dir() else ck.parent / "eval" / f"{ck.stem}_{name}")
    if out.suffix != ".parquet":
        raise InputError(f"--out {args.out!r} must end in .parquet")
    from mobipi_pipeline.io.data_lake import check_writable

    check_writable(out, "--out")  # the default, inside the checkpoint, too
    spec = scene_registry.load_scene(args.scene)
    poses = perturbed_poses(training_base_pose(spec, args.task), args.perturb, args.episodes, args.seed)
    seeds = [args.seed + i for i in range(args.episodes)]
    recs = evaluate(args.checkpoint, args.task, spec, poses, seeds, workers=args.workers, max_steps=args.max_steps,
                    video_dir=args.videos, extra=[{"sigma": args.perturb}] * args.episodes)
    write_records(recs, out)
    k = sum(r["success"] for r in recs)
    print(f"{meta.get('algo', 'policy')} {args.task} in {spec.key}, sigma {args.perturb:g}: success {k}/{len(recs)} = "
          f"{k / len(recs):.0%} -> {out}")
    return 0


COMMANDS = {"policy": cmd_policy}
