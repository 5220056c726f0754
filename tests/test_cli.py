import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from mobipi_pipeline.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_scenes_list_console_script():
    exe = Path(sys.executable).with_name("mobipi")
    out = subprocess.run([str(exe), "scenes", "list"], capture_output=True, text=True, check=True, cwd=ROOT)
    keys = out.stdout.split()
    assert keys[:10] == [f"train-{i}" for i in range(5)] + [f"test-{i}" for i in range(5)]


def test_scene_render_drawer_visible(tmp_path, capsys):
    out = tmp_path / "x.png"
    rc = main(["scene", "render", "--scene", "test-2", "--task", "close_drawer", "--camera", "agentview_right",
               "--out", str(out)])
    assert rc == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (128, 128, 3)
    line = capsys.readouterr().out
    px = int(line.rsplit("target pixels", 1)[1].strip(" )\n"))
    assert px > 50  # the open drawer covers real pixels of the image
    top = tmp_path / "top.png"
    assert main(["scene", "render", "--scene", "test-2", "--task", "close_drawer", "--camera", "topdown",
                 "--out", str(top)]) == 0
    assert np.asarray(Image.open(top)).shape == (128, 128, 3)


def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys):
    cases = [
        (["scene", "render", "--scene", "test-9", "--task", "close_drawer", "--out"], "unknown scene 'test-9'", "train-0"),
        (["scene", "render", "--scene", "test-2", "--task", "fly", "--out"], "unknown task 'fly'", "close_drawer"),
        (["scene", "render", "--scene", "test-2", "--camera", "roof", "--out"], "unknown camera 'roof'", "topdown"),
        (["--profile", "huge", "scenes", "list"], "unknown profile 'huge'", "smoke"),
    ]
    for args, msg, valid in cases:
        out = tmp_path / "y.png"
        full = args + [str(out)] if args[-1] == "--out" else args
        rc = main(full)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, full
        assert len(err) == 1 and msg in err[0] and valid in err[0], err
        assert not out.exists()
    assert list(tmp_path.iterdir()) == []
