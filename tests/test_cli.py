import subprocess
import sys
import time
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


def test_an_unknown_profile_in_the_environment_is_refused_by_every_command(monkeypatch, capsys):
    monkeypatch.setenv("MOBIPI_PROFILE", "bogus")
    assert main(["scenes", "list"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "mobipi: error: MOBIPI_PROFILE: unknown profile 'bogus'; valid choices: smoke, small, oracle, paper"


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


def _tiny_scan(root, n=2, size=16):
    import json

    from mobipi_pipeline.scans.nerfstudio_format import write_frame

    for sub in ("images", "depth", "labels"):
        (root / sub).mkdir(parents=True)
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        fr = write_frame(root, i, rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                         np.full((size, size), 1.5), np.zeros((size, size), int))
        M = np.eye(4)
        M[:3, 3] = [0.1 * i, 0.0, 1.2]
        fr["transform_matrix"] = M.tolist()
        frames.append(fr)
    meta = {"camera_model": "OPENCV", "fl_x": 14.0, "fl_y": 14.0, "cx": 8.0, "cy": 8.0, "w": size, "h": size,
            "frames": frames}
    (root / "transforms.json").write_text(json.dumps(meta))
    return root


def test_unreadable_inputs_and_unwritable_outputs_fail_in_one_line(tmp_path, capsys):
    """Each once a traceback (exit 1), or an error only after the work: now one line naming the file, exit 2."""
    no_depth = _tiny_scan(tmp_path / "no_depth")
    (no_depth / "depth" / "frame_00001.png").unlink()
    bad_png = _tiny_scan(tmp_path / "bad_png")
    (bad_png / "images" / "frame_00000.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "weights.pt").write_bytes(b"")
    cases = [
        (["occupancy", "--scan", str(no_depth), "--out", str(tmp_path / "occ")], "depth/frame_00001.png is missing"),
        (["splat", "train", "--scan", str(bad_png), "--steps", "1", "--backend", "torch", "--out",
          str(tmp_path / "splat")], "images/frame_00000.png is not a readable image"),
        (["policy", "eval", "--checkpoint", str(ckpt), "--task", "close_door", "--scene", "test-0", "--episodes", "1"],
         "policy.json is not UTF-8 text"),
        (["demos", "generate", "--task", "close_door", "--scene", "train-0", "--num", "1", "--out",
          str(tmp_path / "bad_png" / "transforms.json" / "d.hdf5")], "transforms.json is a file, not a folder"),
        (["demos", "generate", "--task", "close_door", "--scene", "train-0", "--num", "1", "--out", "/proc/d.hdf5"],
         "/proc is not writable"),
    ]
    for args, msg in cases:
        if args[0] == "policy":
            (ckpt / "policy.json").write_bytes(b"\xff\xfe{not text")
        rc = main(args)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, args
        assert len(err) == 1 and msg in err[0], (args, err)
    (ckpt / "policy.json").write_text("[1, 2]")
    assert main(cases[2][0]) == 2
    assert "holds a JSON list, expected an object" in capsys.readouterr().err
    assert not (tmp_path / "occ").exists() and not (tmp_path / "splat").exists()
    assert not (ckpt / "eval").exists()


def test_bad_configuration_is_one_line_naming_it(tmp_path, monkeypatch, capsys):
    """Each bad setting is refused in one line naming the variable or file, exit 2, before any work."""
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("x")
    broken = tmp_path / "broken_home"
    broken.mkdir()
    (broken / "dagster.yaml").write_text("storage:\n  sqlite: [\n")
    unknown = tmp_path / "unknown_home"
    unknown.mkdir()
    (unknown / "dagster.yaml").write_text("storage:\n  nosuchstore:\n    base_dir: /tmp/x\n")
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    pg_home = tmp_path / "pg_home"
    pg_home.mkdir()
    (pg_home / "dagster.yaml").write_text(f'storage:\n  postgres:\n    postgres_url: "postgresql://u:p@127.0.0.1:{dead}/d"\n')
    cases = [
        ("MOBIPI_MLFLOW_URI", f"http://127.0.0.1:{dead}", rf"MOBIPI_MLFLOW_URI=http://127.0.0.1:{dead}: no MLflow "
                                                          rf"server answers at 127.0.0.1:{dead} \("),
        ("DAGSTER_HOME", str(pg_home), rf"{pg_home}/dagster.yaml: PostgreSQL at 127.0.0.1:{dead} \(Dagster's "
                                       r"storage\) does not answer \("),
        ("DAGSTER_HOME", str(not_a_folder), rf"DAGSTER_HOME={not_a_folder}: not a folder"),
        ("MOBIPI_DATA_LAKE", "/proc/lake", r"MOBIPI_DATA_LAKE=/proc/lake: the folder cannot be made in /proc \("),
        ("MOBIPI_MLFLOW_URI", "bogus://x", r"MOBIPI_MLFLOW_URI=bogus://x: unsupported scheme 'bogus'; valid: file, "),
        ("DAGSTER_HOME", str(broken), rf"{broken}/dagster.yaml: not valid YAML at line 3"),
        ("DAGSTER_HOME", str(unknown), rf"{unknown}/dagster.yaml: Received unexpected config entry \"nosuchstore\" "
                                       r"at path root:storage\.$"),
        ("MOBIPI_SCENES_FILE", str(tmp_path), rf"scenes file {tmp_path} is not a file"),
    ]
    import re

    for var, value, message in cases:
        with monkeypatch.context() as m:
            m.setenv("MOBIPI_DATA_LAKE", str(tmp_path / "lake"))
            m.setenv("DAGSTER_HOME", str(tmp_path / "home"))
            m.setenv(var, value)
            command = ["scenes", "list"] if var == "MOBIPI_SCENES_FILE" else ["home"]
            t0 = time.monotonic()
            assert main(command) == 2, (var, value)
            assert time.monotonic() - t0 < 15, (var, value)
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and re.fullmatch(r"mobipi: error: " + message + r".*", err), err
            assert not (tmp_path / "lake").exists() and not (tmp_path / "home").exists()  # refused before any work


def test_cheap_arguments_are_refused_before_dagster_or_torch_is_imported():
    """An unknown --tasks / --scenes / --profile costs a fraction of a second whatever the load: refused before
    the graph (Dagster) or the method table (torch) is imported."""
    code = ("import sys\nfrom mobipi_pipeline.cli import main\nrc = main(sys.argv[1:])\n"
            "print(rc, 'torch' in sys.modules, 'dagster' in sys.modules)")
    for args, message in ((["run", "--tasks", "bogus"], "--tasks 'bogus': not a task of this profile"),
                          (["run", "--scenes", "test-9"], "--scenes 'test-9': not a scene of this profile"),
                          (["run", "--profile", "nope"], "unknown profile 'nope'"),
                          (["materialize", "kitchen_scenes", "--profile", "nope"], "unknown profile 'nope'")):
        r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
        assert r.stdout.split() == ["2", "False", "False"], (args, r.stdout, r.stderr)
        assert r.stderr.strip().count("\n") == 0 and message in r.stderr, (args, r.stderr)
