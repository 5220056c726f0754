"""``mobipi scan``, ``mobipi splat`` (train, import, render) and ``mobipi occupancy``: a room's scan and what is made of it."""

from __future__ import annotations

from pathlib import Path

from mobipi_pipeline.cli import checks
from mobipi_pipeline.errors import InputError, unknown_choice


def add_parsers(sub, parser_class) -> None:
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
    spsub = sp.add_subparsers(dest="action", parser_class=parser_class)
    tr = spsub.add_parser("train", help="train a labelled splat from a scan folder; prints held-out PSNR")
    tr.add_argument("--scan", required=True)
    tr.add_argument("--steps", type=int, required=True)
    tr.add_argument("--out", required=True)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--backend", default="auto", help="auto (gsplat with CUDA, else torch), gsplat or torch")
    tr.add_argument("--max-points", type=int, default=None, help="subsample the initial cloud to this many points")
    im = spsub.add_parser("import", help="a standard 3DGS .ply of another tool's (reference 3DGS, gsplat, nerfstudio) "
                                         "as a splat folder: labels voted from the scan, held-out PSNR against it")
    im.add_argument("ply", help="the .ply, in the scan's world frame (transforms.json's: z up, metres)")
    im.add_argument("--scan", required=True, help="the scan of the same room (frames, labels, held-out views)")
    im.add_argument("--out", required=True)
    im.add_argument("--backend", default="auto", help="auto (gsplat with CUDA, else torch), gsplat or torch")
    rd = spsub.add_parser("render", help="render a base camera's view of a splat at a base pose")
    rd.add_argument("--splat", required=True)
    rd.add_argument("--pose", type=float, nargs=3, required=True, metavar=("X", "Y", "YAW"))
    rd.add_argument("--camera", default="agentview_right", help="agentview_left or agentview_right")
    rd.add_argument("--size", type=int, default=224)
    rd.add_argument("--out", required=True)
    oc = sub.add_parser("occupancy", help="2-D occupancy grid from a scan folder")
    oc.add_argument("--scan", required=True)
    oc.add_argument("--out", required=True)


def cmd_scan(args) -> int:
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
    checks.within("--size", args.size, 16, 2048, "pixels")
    spec = scene_registry.load_scene(args.scene)
    with atomic_output_dir(args.out) as tmp:
        m = capture_scan(spec, tmp, args.views // 4, args.size, args.seed, progress=True, heading=args.heading,
                         fixture_state=tasks_fixture_state(spec, args.tasks) or None)
    print(f"wrote scan of {spec.key}: {m['views']} views at {args.size}^2, {m['points']} cloud points -> {args.out}")
    return 0


def cmd_splat(args) -> int:
    from mobipi_pipeline.io.data_lake import atomic_output_dir

    if args.action == "train":
        from mobipi_pipeline.scans.nerfstudio_format import read_scan
        from mobipi_pipeline.splats.pipeline import train_from_scan

        checks.at_least("--steps", args.steps, 1)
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
    if args.action == "import":
        from mobipi_pipeline.scans.nerfstudio_format import read_scan
        from mobipi_pipeline.splats.import_ply import import_ply

        if args.backend not in ("auto", "gsplat", "torch"):
            raise unknown_choice("backend", args.backend, ("auto", "gsplat", "torch"))
        read_scan(args.scan)  # validate before anything is written
        with atomic_output_dir(args.out) as tmp:
            meta = import_ply(Path(args.ply), Path(args.scan), tmp, args.backend)
        h = meta["heldout"]
        labels = {"ply": "the file's own labels", "scan vote": "labels voted from the scan",
                  "none": "no labels (the scan has none): the search scores K_id x K_col"}[meta["labels_from"]]
        print(f"imported {meta['gaussians']:,} Gaussians (SH degree {meta['sh_degree']}, {meta['on_surface']:.0%} on "
              f"the scan's surfaces), {labels}; held-out PSNR {h['psnr']:.2f} dB, SSIM {h['ssim']:.3f}, depth L1 "
              f"{h['depth_l1_m']:.3f} m, label accuracy {h['label_accuracy']:.2f} -> {args.out}")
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
    raise InputError("splat needs an action: train, import or render")


def cmd_occupancy(args) -> int:
    from mobipi_pipeline.io.data_lake import atomic_output_dir
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy

    grid = build_occupancy(read_scan(args.scan, check_images=False))
    with atomic_output_dir(args.out) as tmp:
        meta = write_occupancy(grid, tmp)
    print(f"wrote occupancy {meta['shape'][1]}x{meta['shape'][0]} cells at {meta['resolution']} m, "
          f"{meta['occupied_fraction']:.1%} occupied -> {args.out}")
    return 0


COMMANDS = {"scan": cmd_scan, "splat": cmd_splat, "occupancy": cmd_occupancy}
