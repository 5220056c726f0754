"""Scans: seeded capture, the nerfstudio-style format round trip, geometry conventions, malformed scans."""

import json
import math
import shutil

import numpy as np
import pytest
from PIL import Image

from mobipi_pipeline.scans.nerfstudio_format import ScanError, read_scan
from mobipi_pipeline.scans.pointcloud import backproject
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.sim.geometry import world_to_local_xy


@pytest.fixture(scope="module")
def scan_dir(scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("scan") / "train-0"
    manifest = capture_scan(scenes("train-0"), out, positions=5, size=64, seed=3)
    assert manifest["views"] == 20
    return out


def test_scan_round_trips_and_hides_the_robot(scan_dir):
    scan = read_scan(scan_dir)
    assert len(scan) == 20 and scan.size == (64, 64)
    assert math.isclose(scan.K[0, 0], 64 / (2 * math.tan(math.radians(30))), rel_tol=1e-9)
    heights = sorted({round(float(M[2, 3]), 3) for M in scan.c2w})
    assert heights == [0.3, 1.2, 2.1, 3.0]
    labels = np.stack([scan.labels(i) for i in range(len(scan))])
    assert (labels == scan.label_names.index("robot")).sum() == 0
    assert len(np.unique(labels)) > 8
    rgb = scan.rgb(0)
    assert rgb.shape == (64, 64, 3) and rgb.dtype == np.uint8
    d = scan.depth(0)
    assert d.dtype == np.float32 and np.isfinite(d).all()
    cloud = np.load(scan_dir / "points.npz")
    assert len(cloud["xyz"]) > 1000 and cloud["rgb"].shape == (len(cloud["xyz"]), 3)


def test_scans_are_seeded(scenes, scan_dir, tmp_path):
    again = tmp_path / "again"
    capture_scan(scenes("train-0"), again, positions=5, size=64, seed=3)
    a, b = json.loads((scan_dir / "transforms.json").read_text()), json.loads((again / "transforms.json").read_text())
    assert a == b
    np.testing.assert_array_equal(np.asarray(Image.open(scan_dir / "images/frame_00007.png")),
                                  np.asarray(Image.open(again / "images/frame_00007.png")))


def test_labelled_points_land_on_their_fixture(scenes, scan_dir):
    """Back-projected pixels labelled as a counter module fall inside that module's footprint: the camera
    convention (OpenGL c2w + OpenCV intrinsics), depth scale and labels agree."""
    spec = scenes("train-0")
    scan = read_scan(scan_dir)
    names = scan.label_names
    hits = checked = 0
    for i in range(len(scan)):
        lab = scan.labels(i).reshape(-1)
        pts, idx = backproject(scan.depth(i), scan.K, scan.c2w[i])
        for f in spec.fixtures:
            if f.kind not in ("counter", "sink", "stove", "drawer_cabinet", "door_cabinet"):
                continue
            sel = lab[idx] == names.index(f.name)
            if sel.sum() < 5:
                continue
            local = world_to_local_xy((f.x, f.y), f.yaw, pts[sel, :2])
            inside = (np.abs(local[:, 0]) <= f.width / 2 + 0.03) & (local[:, 1] >= -0.06) & (local[:, 1] <= f.depth + 0.03)
            inside &= pts[sel, 2] <= f.height + 0.35  # faucet / knobs stand above the counter
            hits += inside.sum()
            checked += sel.sum()
    assert checked > 200
    assert hits / checked > 0.97


def test_malformed_scans_are_rejected(scan_dir, tmp_path):
    def copy(name):
        dst = tmp_path / name
        shutil.copytree(scan_dir, dst)
        return dst

    missing = copy("missing")
    (missing / "images" / "frame_00004.png").unlink()
    with pytest.raises(ScanError, match="frame 4: images/frame_00004.png is missing"):
        read_scan(missing)
    small = copy("small")
    Image.new("RGB", (32, 32)).save(small / "images" / "frame_00002.png")
    with pytest.raises(ScanError, match="frame 2: images/frame_00002.png is 32x32, transforms.json says 64x64"):
        read_scan(small)
    nonfinite = copy("nonfinite")
    meta = json.loads((nonfinite / "transforms.json").read_text())
    meta["frames"][5]["transform_matrix"][0][3] = float("nan")
    (nonfinite / "transforms.json").write_text(json.dumps(meta))
    with pytest.raises(ScanError, match="frame 5 .* non-finite"):
        read_scan(nonfinite)
    with pytest.raises(ScanError, match="transforms.json is missing"):
        read_scan(tmp_path / "nowhere")
