"""The main job on a GPU machine: GPU steps in their own lane, bounded by Dagster's concurrency pool ``gpu``
(real instance, real steps: tiny kitchens, scans and splats on the CPU), and ``--tasks`` / ``--scenes``."""

import dataclasses
import subprocess
import sys

import dagster as dg
import pytest
from dagster._core.storage.dagster_run import DagsterRun
from dagster._core.utils import make_new_run_id

from mobipi_pipeline import main_job, profiles
from mobipi_pipeline.assets.step_kinds import GPU_POOL
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.process_control import OWNER_TAG, owner


def test_tasks_and_scenes_keep_a_part_of_the_plan():
    small = profiles.PROFILES["small"]
    part = main_job.plan(small, ["turn_on_stove"], ["test-1"])
    keys = [(s.asset, s.partition) for s in part]
    # every kitchen is still built: the policy's performance sweep reads the test scenes' kitchens
    assert {p for a, p in keys if a == "kitchen_scenes"} == {*small.train_scenes, *small.test_scenes}
    assert {p for a, p in keys if a == "scene_splats"} == {"test-1"}
    assert [p for a, p in keys if a in ("pose_optimisation_runs", "evaluation_runs")] == ["test-1|turn_on_stove"] * 2
    assert {p for a, p in keys if a in ("mimicgen_demos", "dino_feature_banks")} == {"turn_on_stove"}
    assert keys[-1] == ("benchmark_report", None)
    full = main_job.plan(small)
    assert len(part) < len(full) and set(keys) <= {(s.asset, s.partition) for s in full}
    with pytest.raises(InputError, match=r"^--tasks 'open_oven': not a task of this profile; valid: close_drawer, turn_on_stove$"):
        main_job.plan(small, ["open_oven"])
    with pytest.raises(InputError, match=r"^--scenes 'train-0': not a scene of this profile; valid: test-0, "):
        main_job.plan(small, None, ["train-0"])


def test_bad_subset_on_the_command_line_is_one_line(tmp_path):
    env = {"DAGSTER_HOME": str(tmp_path / "home"), "MOBIPI_DATA_LAKE": str(tmp_path / "lake"), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-m", "mobipi_pipeline.cli", "run", "--profile", "small", "--scenes",
                          "test-9"], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("mobipi: error: --scenes 'test-9': not a scene")
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "home").exists() and not (tmp_path / "lake").exists()  # refused before any work


def test_gpu_lane_sets_the_instance_pool(monkeypatch):
    with dg.instance_for_test() as instance:
        monkeypatch.delenv("MOBIPI_GPU_SLOTS", raising=False)
        assert main_job.gpu_lane(instance) == 0  # no CUDA here: GPU steps share the CPU lane, no limit is set
        assert GPU_POOL not in instance.event_log_storage.get_concurrency_keys()
        assert main_job.gpu_lane(instance, 3) == 3
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).slot_count == 3
        monkeypatch.setenv("MOBIPI_GPU_SLOTS", "2")
        assert main_job.gpu_lane(instance) == 2
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).slot_count == 2
        monkeypatch.setenv("MOBIPI_GPU_SLOTS", "two")
        with pytest.raises(InputError, match=r"^MOBIPI_GPU_SLOTS='two': expected a non-negative integer"):
            main_job.gpu_lane(instance)


def test_gpu_steps_wait_for_the_dagster_pool(tmp_path, monkeypatch):
    """The main job's GPU lane lets both splat trainings start, but the pool's limit (1, set on the instance as
    the UI would) makes Dagster hold the second until the first is done."""
    tiny = dataclasses.replace(profiles.PROFILES["smoke"], name="pooltest", train_scenes=("train-0",),
                               test_scenes=("test-0", "test-1"), scan_positions=6, scan_image_size=40,
                               splat_steps=60, splat_init_points=3000)
    monkeypatch.setitem(profiles.PROFILES, "pooltest", tiny)
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(tmp_path / "lake"))
    monkeypatch.setenv("MOBIPI_PROFILE", "pooltest")
    steps = [main_job.Step("kitchen_scenes", s, ()) for s in ("test-0", "test-1")]
    steps += [main_job.Step("scene_scans", s, (("kitchen_scenes", s),)) for s in ("test-0", "test-1")]
    steps += [main_job.Step("scene_splats", s, (("scene_scans", s),)) for s in ("test-0", "test-1")]
    monkeypatch.setattr(main_job, "plan", lambda p, *a: steps)
    monkeypatch.setattr(main_job, "gpu_lane", lambda instance, requested=None: 2)
    lines = []
    with dg.instance_for_test() as instance:
        monkeypatch.setattr(dg.DagsterInstance, "get", staticmethod(lambda: instance))
        instance.event_log_storage.set_concurrency_slots(GPU_POOL, 1)
        out = main_job.run_profile("pooltest", printer=lines.append, jobs=1)
        assert out["materialised"] == 6 and out["gpu_slots"] == 2
        assert any("GPU steps: 2 at once beside 1 CPU steps" in line for line in lines)
        spans, blocked = [], 0
        for run in instance.get_runs(filters=dg.RunsFilter(job_name="materialize_scene_splats")):
            events = instance.all_logs(run.run_id)
            start = next(e.timestamp for e in events if e.dagster_event and e.dagster_event.event_type_value
                         == "STEP_START" and e.step_key == "scene_splats")
            end = next(e.timestamp for e in events if e.dagster_event and e.dagster_event.event_type_value
                       == "STEP_SUCCESS" and e.step_key == "scene_splats")
            spans.append((start, end))
            blocked += any("blocked by limit for pool gpu" in (e.message or "") for e in events)
        assert len(spans) == 2
        (a0, a1), (b0, b1) = sorted(spans)
        assert a1 <= b0  # one splat at a time: the pool, not the lane, held the second
        assert blocked == 1
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).active_slot_count == 0

        # a run killed while holding a slot (its owner is gone) gives the slot back on the next start
        from mobipi_pipeline.resources.stale_state import sweep_dagster_runs

        proc = subprocess.Popen(["sleep", "30"])
        gone = owner(proc.pid)
        proc.kill()
        proc.wait()
        run = DagsterRun(job_name="materialize_scene_splats", run_id=make_new_run_id(),
                         status=dg.DagsterRunStatus.STARTED, tags={OWNER_TAG: gone})
        instance.run_storage.add_run(run)
        assert instance.event_log_storage.claim_concurrency_slot(GPU_POOL, run.run_id, "s", 0).is_claimed
        assert sweep_dagster_runs(instance) == [run.run_id]
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).active_slot_count == 0
