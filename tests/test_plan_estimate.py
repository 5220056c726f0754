"""``mobipi run --plan``: the main job's scheduling simulated on estimated step times, small within 20 minutes
on a 16-core GPU machine, and a plan that touches nothing."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mobipi_pipeline import main_job
from mobipi_pipeline.main_job import Step
from mobipi_pipeline.plan_estimate import CPU_2CORE, GPU_16CORE, estimate, lanes, schedule
from mobipi_pipeline.profiles import get_profile

ROOT = Path(__file__).resolve().parents[1]


def test_the_schedule_follows_the_main_jobs_lanes_and_order():
    a, b, c = Step("a", None, ()), Step("b", None, (("a", None),)), Step("c", None, ())
    secs = {("a", None): 10.0, ("b", None): 5.0, ("c", None): 7.0}
    cpu = {k: "cpu" for k in secs}
    assert schedule([a, b, c], secs, cpu, jobs=1, gpu=0) == 22.0      # one after another
    assert schedule([a, b, c], secs, cpu, jobs=2, gpu=0) == 15.0      # c beside a, then b
    assert schedule([a, b, c], secs, cpu, jobs=2, gpu=0, startup_s=3.0) == 18.0  # two processes start once each
    gpu = {**cpu, ("c", None): "gpu"}
    assert schedule([a, c, b], secs, gpu, jobs=1, gpu=1) == 15.0      # c in the GPU lane beside a
    assert schedule([a, c, b], secs, gpu, jobs=1, gpu=0) == 22.0      # no GPU lane: c takes the CPU slot
    # an upstream step outside the plan (up to date, or another run's) does not hold a step back
    assert schedule([b], secs, cpu, jobs=1, gpu=0) == 5.0


def test_the_smoke_estimate_reproduces_its_reference_run_and_small_fits_20_minutes():
    smoke, small = get_profile("smoke"), get_profile("small")
    # the 2-core CPU's smoke run the CPU costs come from: 626 s (docs/results/2026-12-25_cpu_smoke_compiled_kernels)
    est = estimate(main_job.plan(smoke), smoke, CPU_2CORE)
    assert est.jobs == 2 and est.gpu_slots == 0 and 0.8 * 626 <= est.seconds <= 1.2 * 626
    assert [k[0] for k, _ in est.critical_path][-1] == "benchmark_report"
    assert lanes(GPU_16CORE) == (4, 4) and lanes(CPU_2CORE.at(8), jobs=3) == (3, 0)
    gpu = estimate(main_job.plan(small), small, GPU_16CORE)
    assert gpu.seconds <= 20 * 60, gpu.seconds  # issue 55: small within 20 minutes on one 16-core GPU machine
    assert not any(k[0] in ("mimicgen_nav_demos", "bc_with_nav_policy") for k in gpu.costs)  # (paper's)
    # more cores, no slower; the estimate grows with the work
    assert estimate(main_job.plan(small), small, GPU_16CORE.at(32)).seconds <= gpu.seconds
    assert estimate(main_job.plan(get_profile("paper")), get_profile("paper"), GPU_16CORE).seconds > gpu.seconds


def test_imported_policies_and_splats_are_planned_as_imports_not_training(tmp_path):
    import dataclasses

    smoke = get_profile("smoke")
    (tmp_path / "model.pth").write_bytes(b"")
    (tmp_path / "room.ply").write_bytes(b"")
    mine = dataclasses.replace(smoke, name="imports", policy_files=(f"close_door={tmp_path / 'model.pth'}",),
                               splat_files=(f"test-0={tmp_path / 'room.ply'}",))
    trained, imported = (estimate(main_job.plan(p), p, CPU_2CORE) for p in (smoke, mine))
    policy, splat0, splat1 = ("bet_policy", "close_door"), ("scene_splats", "test-0"), ("scene_splats", "test-1")
    assert imported.costs[policy].seconds < 0.1 * trained.costs[policy].seconds
    assert imported.costs[splat0].seconds < 0.1 * trained.costs[splat0].seconds
    assert imported.costs[splat1].seconds == trained.costs[splat1].seconds  # test-1's splat is still trained
    assert imported.seconds < trained.seconds


def _mobipi(args, tmp_path):
    env = dict(os.environ, DAGSTER_HOME=str(tmp_path / "home"), MOBIPI_DATA_LAKE=str(tmp_path / "lake"),
               PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "mobipi_pipeline.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_mobipi_run_plan_prints_steps_estimates_and_critical_path_and_touches_nothing(tmp_path):
    out = _mobipi(["run", "--plan", "--profile", "small", "--gpu-cores", "32"], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout
    for asset in ("kitchen_scenes", "mimicgen_demos", "scene_splats", "bet_policy", "pose_optimisation_runs",
                  "evaluation_runs", "manipulation_performance", "benchmark_report"):
        assert f"\n  {asset} " in text, asset
    assert "plan: profile small, 54 steps" in text
    assert "estimate on this machine (2-core CPU" in text or "estimate on this machine (GPU machine" in text
    assert "estimate on a GPU machine (GPU machine, 32 cores; 8 CPU steps + 4 GPU steps at a time)" in text
    assert text.count("critical path (") == 2 and "not measured, assumed:" in text
    assert not (tmp_path / "home").exists() and not (tmp_path / "lake").exists()
    bad = _mobipi(["run", "--plan", "--gpu-cores", "0"], tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip() == "mobipi: error: --gpu-cores 0: expected at least 1"


@pytest.mark.parametrize("name", ["smoke", "small", "oracle", "paper"])
def test_every_profile_has_a_cost_for_every_step(name):
    p = get_profile(name)
    for machine in (CPU_2CORE, GPU_16CORE):
        est = estimate(main_job.plan(p), p, machine)
        assert all(c.seconds > 0 for c in est.costs.values()) and est.seconds >= max(c.seconds for c in est.costs.values())
