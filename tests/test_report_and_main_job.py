"""The report builds from a small set of stored records; the main job skips what is up to date."""

import dataclasses
import os
import json

import numpy as np
import pandas as pd
import pytest

from mobipi_pipeline import profiles
from mobipi_pipeline.benchmark.report import drift_flags, success_table
from mobipi_pipeline.benchmark.report_build import build_report
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.io.data_lake import DataLake


def _records(task, scene, rates, seeds=(1, 2), episodes=5, rng=None):
    rows = []
    rng = rng or np.random.default_rng(0)
    for m, p in rates.items():
        for s in seeds:
            for e in range(episodes):
                ok = bool(rng.random() < p)
                rows.append({"task": task, "scene": scene, "method": m, "eval_seed": s, "eval_episode": e,
                             "success": ok, "base_x": 1.0 + e * 0.1, "base_y": 1.0, "base_yaw": 0.3,
                             "reached_x": 1.0 + e * 0.1, "reached_y": 1.02, "reached_yaw": 0.31, "start_x": 2.0,
                             "start_y": 2.0, "start_yaw": 0.0,
                             "policy": "bet" if m == "bc_with_nav" else "robomimic BC-RNN, model_epoch_2.pth"})
    return pd.DataFrame(rows)


def test_report_builds_from_stored_records(tmp_path, scenes):
    from mobipi_pipeline.scans.occupancy import OccupancyGrid

    prof = dataclasses.replace(profiles.PROFILES["smoke"], name="rep", tasks=("close_drawer",), test_scenes=("test-0",))
    lake = DataLake(tmp_path / "rep")
    rates = {"mobipi": 0.6, "policy_default": 0.9, "nav_to_object": 0.2, "mobipi_no_kid": 0.0}
    with lake.writing("evaluation_runs", "test-0|close_drawer") as tmp:
        _records("close_drawer", "test-0", rates).to_parquet(tmp / "records.parquet")
        (tmp / "summary.json").write_text(json.dumps({"visual_feasibility": 0.12}))
    with lake.writing("manipulation_performance", "close_drawer") as tmp:
        (tmp / "summary.json").write_text(json.dumps({"fit": {"phi": 0.15, "gamma": 4.6, "c0": 0.9},
                                                      "sweep": [{"sigma": s} for s in (0.0, 0.05, 0.3)]}))
    occ = OccupancyGrid(np.zeros((80, 100), bool), np.zeros(2), 0.05, np.array([0, 0, 5.0, 4.0]), np.zeros((80, 100), bool))
    with lake.writing("occupancy_maps", "test-0") as tmp:
        occ.to_npz(tmp / "occupancy.npz")
    out = build_report(lake, prof)
    md = out["markdown"]
    assert "| close_drawer | robomimic BC-RNN, model_epoch_2.pth |" in md  # the policy the placements ran
    from mobipi_pipeline.benchmark.evaluation import policy_label

    assert policy_label({"algo": "bet"}) == "bet"  # the project's own, and another library's by its file or step
    assert policy_label({"peer": "robomimic", "algo": "robomimic BC", "source": "/r/models/model_epoch_20.pth",
                         "file": "model.pth"}) == "robomimic BC, model_epoch_20.pth"
    assert policy_label({"peer": "lerobot", "algo": "lerobot ACT", "file": "model",
                         "source": "/o/checkpoints/000200/pretrained_model"}) == "lerobot ACT, checkpoint 000200"
    assert "0.29 / 0.92" in md and "| mobipi_no_kid |" in md
    assert "0.150" in md and "0.206" in md and "0.120" in md  # phi ours / paper, S_v
    # a summary without recorded limits (written before they were recorded): the smoke profile's limits
    assert f"Episodes stop after {prof.eval_horizon(500)} steps (BC w/ Nav {prof.eval_horizon(800)})" in md
    assert prof.eval_horizon(500) == 400
    root = lake.path("benchmark_report")
    for name in ("report.md", "report.html", "success_table.csv", "bar_chart.png", "reached_close_drawer_test-0.png",
                 "records.parquet"):
        assert (root / name).is_file(), name
    table = pd.read_csv(root / "success_table.csv")
    row = table[(table.method == "policy_default")].iloc[0]
    assert row["episodes"] == 10 and row["seeds"] == 2 and row["mean"] == row["successes"] / 10
    assert row["ci_low"] <= row["mean"] <= row["ci_high"] and row["ci_high"] - row["ci_low"] > 0.2  # 10 episodes
    # every cell: successes/episodes = rate [Wilson 95 %]; mobipi's also its ratio to policy_default
    recs = _records("close_drawer", "test-0", rates)
    k = {m: int(g["success"].sum()) for m, g in recs.groupby("method")}
    assert f"| {k['mobipi']}/10 = {k['mobipi'] / 10:.2f} [" in md
    assert f"{k['mobipi'] / k['policy_default']:.2f} × policy_default" in md
    part = out["partition_tables"]["close_drawer|test-0"]
    assert {r["method"] for r in part} == set(rates) and all(r["episodes"] == 10 for r in part)
    # the HTML page stands alone: the same table, the chart and the map inlined, nothing fetched
    page = (root / "report.html").read_text()
    assert f"<td>{k['mobipi']}/10 = {k['mobipi'] / 10:.2f} [" in page and "<th>policy_default</th>" in page
    assert page.count('<img src="data:image/png;base64,') == 2 and "http" not in page
    assert out["flags"] == []
    # a rerun with very different results is flagged against the previous report
    with lake.writing("evaluation_runs", "test-0|close_drawer") as tmp:
        flipped = {"mobipi": 0.0, "policy_default": 0.9, "nav_to_object": 0.2, "mobipi_no_kid": 0.0}
        _records("close_drawer", "test-0", flipped, episodes=20).to_parquet(tmp / "records.parquet")
        # a partition states the step limits it ran with; the report states those, not the profile's
        (tmp / "summary.json").write_text(json.dumps({"visual_feasibility": 0.12,
                                                      "max_steps": {"policy": 120, "mobile": 200}}))
    out2 = build_report(lake, prof)
    assert [f["method"] for f in out2["flags"]] == ["mobipi"]
    assert "Episodes stop after 120 steps (BC w/ Nav 200)" in out2["markdown"]
    with pytest.raises(InputError, match="no evaluation_runs partition"):
        build_report(DataLake(tmp_path / "empty"), prof)


def test_success_intervals_are_wilson_95():
    from mobipi_pipeline.benchmark.report import ratio_to_default

    rows = [{"task": "t", "method": m, "eval_seed": e % 2, "success": e < k}
            for m, k in (("mobipi", 7), ("policy_default", 10)) for e in range(12)]
    t = success_table(pd.DataFrame(rows))
    r = t[t.method == "mobipi"].iloc[0]
    # Wilson score interval of 7/12 at z = 1.96 (by hand: centre 0.5631, half-width 0.2436)
    assert r["ci_low"] == pytest.approx(0.3195, abs=2e-4) and r["ci_high"] == pytest.approx(0.8067, abs=2e-4)
    d = t[t.method == "policy_default"].iloc[0]
    assert d["ci_high"] < 1.0 and d["ci_low"] == pytest.approx(0.5520, abs=2e-4)
    assert ratio_to_default(t, "t") == pytest.approx(0.7) and ratio_to_default(t, "other") is None


def test_phi_outside_its_sweep_is_shown_as_a_bound():
    from mobipi_pipeline.benchmark.report import phi_cell

    # smoke's sweep (sigma 0 and 0.1, 1 of 2 each) fits a flat S: phi 2,953,396
    assert phi_cell(2953396.4, [0.0, 0.1]) == "> 0.1 (S halves beyond the sweep)"
    assert phi_cell(2e-5, [0.0, 0.05, 0.1]) == "< 0.05 (S halves before its first σ)"
    assert phi_cell(0.0714, [0.0, 0.05, 0.1]) == "0.071" and phi_cell(None, [0.0, 0.1]) == "—"


def test_drift_flags_ignore_noise():
    a = success_table(_records("t", "s", {"m": 0.5}, episodes=20, rng=np.random.default_rng(1)))
    b = success_table(_records("t", "s", {"m": 0.5}, episodes=20, rng=np.random.default_rng(2)))
    assert drift_flags(a, b) == []


def test_main_job_second_run_materialises_nothing(tmp_path, monkeypatch):
    import dagster as dg

    from mobipi_pipeline import main_job

    tiny = dataclasses.replace(profiles.PROFILES["smoke"], name="jobtest", train_scenes=("train-0",),
                               test_scenes=("test-0",), demos_per_task=1, camera_size=32)
    monkeypatch.setitem(profiles.PROFILES, "jobtest", tiny)
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(tmp_path / "lake"))
    monkeypatch.setenv("MOBIPI_PROFILE", "jobtest")
    # smoke's benchmark runs no mobile method: no mobile demos, no BC w/ Nav, no scan of a training layout
    lean = main_job.plan(tiny)
    assert not {"mimicgen_nav_demos", "bc_with_nav_policy"} & {s.asset for s in lean}
    assert ("scene_scans", "train-0") not in [(s.asset, s.partition) for s in lean] and len(lean) == 12
    assert "diffusion_policy" not in {s.asset for s in lean}  # smoke trains the policy its benchmark runs only
    full = main_job.plan(dataclasses.replace(tiny, methods=None, policy_algos=("bet", "diffusion")))
    assert [s.asset for s in full][-1] == "benchmark_report" and len(full) == 17
    order = [s.asset for s in full]
    # the training layout is scanned for its occupancy grid, which plans the mobile demos' drives
    assert ("occupancy_maps", "train-0") in [(s.asset, s.partition) for s in full]
    assert order.index("mimicgen_nav_demos") < order.index("bc_with_nav_policy") < order.index("evaluation_runs")
    # a free slot goes to the first ready step of the plan: the policy before the bank, the evaluations before
    # the policy's performance sweep, which only the report reads
    assert order.index("bet_policy") < order.index("dino_feature_banks")
    assert order.index("evaluation_runs") < order.index("manipulation_performance") < order.index("benchmark_report")
    with pytest.raises(InputError, match=r"unknown placement method in profile 'jobtest' 'teleport'; valid choices: "
                                         r"mobipi, policy_default"):
        main_job.plan(dataclasses.replace(tiny, methods=("mobipi", "teleport")))
    # the two scenes and one scan: real steps (one with an upstream) without the slow tail of demos and policies
    sub = [s for s in full if s.asset == "kitchen_scenes" or (s.asset, s.partition) == ("scene_scans", "test-0")]
    assert [s.asset for s in sub] == ["kitchen_scenes", "kitchen_scenes", "scene_scans"]
    monkeypatch.setattr(main_job, "plan", lambda p, *a: sub)
    with dg.instance_for_test() as instance:
        monkeypatch.setattr(dg.DagsterInstance, "get", staticmethod(lambda: instance))
        # two steps at a time in worker processes (the two scenes at once), then one at a time in this process
        first = main_job.run_profile("jobtest", printer=lambda *_: None, jobs=2)
        assert first["materialised"] == 3 and first["up_to_date"] == 0
        second = main_job.run_profile("jobtest", printer=lambda *_: None, jobs=2)
        assert second["materialised"] == 0 and second["up_to_date"] == 3
        runs = instance.get_runs()
        assert len(runs) == 3
        # each run is named by what it built (not Dagster's "__ephemeral_asset_job__")
        assert sorted(r.job_name for r in runs) == ["materialize_kitchen_scenes"] * 2 + ["materialize_scene_scans"]
        # a truncated artifact is not reused: its step runs again, and so does every step downstream of it
        lake = tmp_path / "lake" / "jobtest"
        scene_xml = next((lake / "kitchen_scenes" / "train-0").rglob("*.xml"))
        size = scene_xml.stat().st_size
        os.truncate(scene_xml, 1000)
        lines = []
        again = main_job.run_profile("jobtest", printer=lines.append, jobs=1)
        assert again["materialised"] == 1 and again["up_to_date"] == 2, lines
        assert any(f"{scene_xml.name} is 1,000 bytes, was {size:,} since it was made" in line for line in lines), lines
        assert scene_xml.stat().st_size == size
        frame = sorted((lake / "scene_scans" / "test-0").rglob("*.png"))[0]
        data = bytearray(frame.read_bytes())
        data[-20] ^= 0xFF  # the same size, other content
        frame.write_bytes(bytes(data))
        lines = []
        again = main_job.run_profile("jobtest", printer=lines.append, jobs=1)
        assert again["materialised"] == 1 and any("other content than it was made with" in line for line in lines)
        (lake / "kitchen_scenes" / "test-0" / "notes.txt").write_text("a file the step did not make is not its own")
        assert main_job.run_profile("jobtest", printer=lambda *_: None, jobs=1)["materialised"] == 0
        # one run at a time on a lake: while another process holds it, a second run is refused and names it; once
        # that process is killed (the kernel drops its lock), a run goes ahead
        import signal
        import subprocess
        import sys

        holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pathlib import Path; "
                                   "from mobipi_pipeline.io.run_lock import exclusive_run\n"
                                   "with exclusive_run(Path(sys.argv[1]), 'x'):\n print('held', flush=True); "
                                   "time.sleep(600)", str(lake / ".main_job")], stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            with pytest.raises(InputError, match=rf"the jobtest lake .*: another mobipi run \(pid {holder.pid}, since "):
                main_job.run_profile("jobtest", printer=lambda *_: None, jobs=1)
        finally:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
        assert main_job.run_profile("jobtest", printer=lambda *_: None, jobs=1)["up_to_date"] == 3
        # a removed artifact is rebuilt, and so is everything downstream of it
        import shutil

        shutil.rmtree(tmp_path / "lake" / "jobtest" / "kitchen_scenes" / "test-0")
        # a step that fails (its scene is gone) stops the job with the step and the reason, in a worker or here
        monkeypatch.setattr(main_job, "plan", lambda p, *a: [main_job.Step("scene_scans", "test-0", ())])
        for jobs in (2, 1):
            with pytest.raises(RuntimeError, match=r"scene_scans test-0 failed \(run .*kitchen_scenes"):
                main_job.run_profile("jobtest", printer=lambda *_: None, jobs=jobs)
        monkeypatch.setattr(main_job, "plan", lambda p, *a: sub)
        third = main_job.run_profile("jobtest", printer=lambda *_: None, jobs=1)
        assert third["materialised"] == 2 and third["up_to_date"] == 1
