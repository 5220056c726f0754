"""mobipi scan / splat train / splat import / splat render / occupancy, including bad input (exit 2, nothing written)."""

import numpy as np
from PIL import Image

from mobipi_pipeline.cli import main


def test_scan_splat_render_occupancy(tmp_path, capsys, reference_ply):
    scan = tmp_path / "scan"
    # the reference's random pattern: 4 positions facing fixtures see too little floor for the occupancy grid
    assert main(["scan", "--scene", "train-1", "--views", "16", "--size", "40", "--heading", "random",
                 "--out", str(scan)]) == 0
    assert (scan / "transforms.json").exists()
    few = tmp_path / "few"
    assert main(["scan", "--scene", "train-1", "--views", "16", "--size", "40", "--out", str(few)]) == 0
    assert main(["occupancy", "--scan", str(few), "--out", str(tmp_path / "occ_few")]) == 2
    assert "too few floor points" in capsys.readouterr().err and not (tmp_path / "occ_few").exists()
    splat = tmp_path / "splat"
    assert main(["splat", "train", "--scan", str(scan), "--steps", "40", "--out", str(splat), "--backend", "torch",
                 "--max-points", "2000"]) == 0
    assert "held-out PSNR" in capsys.readouterr().out
    # the splat as another tool writes it, imported: labels voted from the scan; moved out of its frame: refused
    from mobipi_pipeline.splats.model import load_splat

    params, _ = load_splat(splat)
    ply = reference_ply(params, tmp_path / "other_tool.ply")
    assert main(["splat", "import", str(ply), "--scan", str(scan), "--out", str(tmp_path / "imported"),
                 "--backend", "torch"]) == 0
    out = capsys.readouterr().out
    assert "SH degree 3" in out and "labels voted from the scan" in out and "held-out PSNR" in out
    assert load_splat(tmp_path / "imported")[1]["labels_from"] == "scan vote"
    reference_ply(params, ply, shift=(0.0, 0.0, 3.0))
    assert main(["splat", "import", str(ply), "--scan", str(scan), "--out", str(tmp_path / "moved")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other_tool.ply" in err[0] and "not in the scan's world frame" in err[0], err
    assert not (tmp_path / "moved").exists()
    png = tmp_path / "view.png"
    assert main(["splat", "render", "--splat", str(splat), "--pose", "2.0", "1.5", "1.57", "--camera", "agentview_left",
                 "--size", "48", "--out", str(png)]) == 0
    img = np.asarray(Image.open(png))
    assert img.shape == (48, 48, 3) and img.std() > 1
    occ = tmp_path / "occ"
    assert main(["occupancy", "--scan", str(scan), "--out", str(occ)]) == 0
    assert (occ / "occupancy.npz").exists() and (occ / "occupancy.png").exists()


def test_bad_inputs_write_nothing(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["scan", "--scene", "train-1", "--views", "6", "--out", str(out)]) == 2
    assert main(["scan", "--scene", "nope", "--views", "8", "--out", str(out)]) == 2
    assert main(["splat", "train", "--scan", str(tmp_path / "missing"), "--steps", "5", "--out", str(out)]) == 2
    assert main(["occupancy", "--scan", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert main(["splat", "render", "--splat", str(tmp_path / "missing"), "--pose", "0", "0", "0", "--out", str(out) + ".png"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5 and "multiple of 4" in err[0] and "unknown scene 'nope'" in err[1]
    assert "transforms.json is missing" in err[2] and "no splat.pt" in err[4]
    assert list(tmp_path.iterdir()) == []
