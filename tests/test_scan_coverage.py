"""What a small scan must get right for its splat to reconstruct the room: cameras turned towards the fixtures,
the colour behind the scene taken from the scan (the kitchens' sky is black), the room as the tasks find it,
and one-line errors for scans and splat folders that cannot be used."""

import json
import math

import numpy as np
import pytest
import torch

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.scans.scan_poses import AIM_JITTER_DEG, LATERAL_M, STANDOFF_M, scan_poses
from mobipi_pipeline.sim.footprint import footprint_free, tasks_fixture_state
from mobipi_pipeline.sim.geometry import world_to_local_xy
from mobipi_pipeline.splats.model import load_splat, save_splat
from mobipi_pipeline.splats.trainer import scan_background, train_splat


def _facing(spec, bases):
    """Per base pose, the fixtures it stands in front of (within STANDOFF_M ahead, LATERAL_M aside) and faces
    (heading within AIM_JITTER_DEG of the fixture's inward normal), as a bool matrix (poses, fixtures)."""
    out = np.zeros((len(bases), len(spec.fixtures)), bool)
    for j, f in enumerate(spec.fixtures):
        local = world_to_local_xy((f.x, f.y), f.yaw, bases[:, :2])
        err = np.degrees(np.abs(np.angle(np.exp(1j * (bases[:, 2] - f.yaw - math.pi / 2)))))
        out[:, j] = ((np.abs(local[:, 0]) <= LATERAL_M + 1e-9) & (-local[:, 1] >= STANDOFF_M[0] - 1e-9)
                     & (-local[:, 1] <= STANDOFF_M[1] + 1e-9) & (err <= AIM_JITTER_DEG + 1e-6))
    return out


def test_fixture_headings_stand_before_every_fixture_and_random_ones_do_not(scenes):
    spec = scenes("test-0")
    c2w, bases = scan_poses(spec, 40, seed=3, heading="fixtures")
    assert c2w.shape == (160, 4, 4) and footprint_free(spec, bases, margin=0.05).all()
    facing = _facing(spec, bases)
    assert facing.any(1).all()  # every position stands before a fixture and faces it
    reachable = [j for j, f in enumerate(spec.fixtures) if f.kind != "wall_cabinet"]
    assert facing[:, reachable].any(0).all()  # every floor fixture got its turn
    # the camera looks along its heading: -z of the c2w (OpenGL axes) projected on the floor
    fwd = -c2w[::4, :3, 2]
    np.testing.assert_allclose(np.arctan2(fwd[:, 1], fwd[:, 0]), np.angle(np.exp(1j * bases[:, 2])), atol=1e-9)
    _, rand = scan_poses(spec, 40, seed=3, heading="random")
    assert (~_facing(spec, rand).any(1)).sum() >= 20  # uniform poses mostly face no fixture from before it
    with pytest.raises(InputError, match="scan heading"):
        scan_poses(spec, 4, seed=3, heading="spiral")


def test_base_camera_adds_a_fifth_view_at_the_base_cameras_height():
    from mobipi_pipeline.scene_registry import load_scene

    c2w, bases = scan_poses(load_scene("test-1"), 3, seed=0, heading="fixtures", base_camera=True)
    assert c2w.shape == (15, 4, 4)
    fifth = c2w[4::5]
    np.testing.assert_allclose(fifth[:, 2, 3], 1.95)
    np.testing.assert_allclose(np.degrees(np.arcsin(-fifth[:, 2, 2])), -32.5, atol=1e-9)


def test_task_state_opens_each_close_tasks_target(scenes):
    spec = scenes("test-0")
    state = tasks_fixture_state(spec, ["close_door", "close_drawer", "turn_on_stove"])
    door = spec.fixture(spec.targets["close_door"]).joint("door")
    drawer = spec.fixture(spec.targets["close_drawer"]).joint("drawer")
    assert set(state) == {door.name, drawer.name}
    assert door.normalised(state[door.name]) == pytest.approx(0.95)
    assert drawer.normalised(state[drawer.name]) == pytest.approx(0.95)
    assert tasks_fixture_state(spec, ["turn_on_stove"]) == {}


def test_scan_background_is_the_sky_the_scan_saw():
    rgb = torch.full((2, 8, 8, 3), 0.6)
    depth = torch.ones(2, 8, 8)
    assert scan_background(rgb, depth) == (1.0, 1.0, 1.0)  # no pixel without depth: white
    rgb[0, :3] = torch.tensor([0.0, 0.02, 0.05])
    depth[0, :3] = 0.0
    assert scan_background(rgb, depth) == pytest.approx((0.0, 0.02, 0.05))
    assert scan_background(rgb, torch.zeros(2, 8, 8)) == (1.0, 1.0, 1.0)  # a scan without depth at all


@pytest.fixture(scope="module")
def door_scan(scenes, tmp_path_factory):
    root = tmp_path_factory.mktemp("scan")
    spec = scenes("test-0")
    m = capture_scan(spec, root, positions=6, size=32, seed=1, heading="fixtures",
                     fixture_state=tasks_fixture_state(spec, ["close_door"]))
    return spec, root, m


def test_a_scan_of_the_kitchens_sees_black_sky_and_records_how_it_was_taken(door_scan):
    spec, root, m = door_scan
    meta = json.loads((root / "transforms.json").read_text())
    assert meta["heading"] == "fixtures" and m["heading"] == "fixtures"
    assert list(m["fixture_state"]) == [spec.fixture(spec.targets["close_door"]).joint("door").name]
    scan = read_scan(root)
    sky = np.concatenate([scan.rgb(i)[scan.depth(i) == 0] for i in range(len(scan))])
    assert len(sky) > 0 and np.median(sky, 0).max() < 30  # the sky beyond the walls renders (near) black


def test_a_scan_too_small_or_empty_is_refused_in_one_line(door_scan):
    _, root, _ = door_scan
    scan = read_scan(root)
    pts = dict(np.load(root / "points.npz"))
    with pytest.raises(InputError, match="steps must be at least 1"):
        train_splat(scan, pts, steps=0, backend="torch")
    one = read_scan(root)
    one.frames, one.c2w = one.frames[:1], one.c2w[:1]
    with pytest.raises(InputError, match="1 view.*at least 2"):
        train_splat(one, pts, steps=5, backend="torch")
    with pytest.raises(InputError, match="point cloud .* is empty"):
        train_splat(scan, {k: v[:0] for k, v in pts.items()}, steps=5, backend="torch")


def test_a_splat_folder_of_an_older_format_is_refused(door_scan, tmp_path):
    _, root, _ = door_scan
    scan = read_scan(root)
    pts = dict(np.load(root / "points.npz"))
    res = train_splat(scan, pts, steps=2, backend="torch", densify=False)
    assert res.background == pytest.approx((0.0, 0.0, 0.0), abs=0.05)
    save_splat(res.params, tmp_path, scan.label_names, {"background": list(res.background)})
    params, meta = load_splat(tmp_path)
    assert meta["background"] == list(res.background) and set(params) == set(res.params)
    old = {k: v for k, v in meta.items() if k != "format"}
    (tmp_path / "splat.json").write_text(json.dumps(old))
    with pytest.raises(InputError, match=r"format 1, this version reads format 2"):
        load_splat(tmp_path)
    (tmp_path / "splat.json").write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        load_splat(tmp_path)
