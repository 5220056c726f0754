import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from mobipi_pipeline.sim.layout import scene_for_key  # noqa: E402

# The test files that take longest, with the seconds of their tests in a full suite on the 2-core CPU (a fresh
# clone of 72e4984, 2026-12-25, two workers). scripts/test.sh hands files to its workers in collection order
# (`--dist loadfile --no-loadscope-reorder`), and this order is heaviest first: xdist's own order (most tests
# first) started robomimic's, LeRobot's and the fault tests (few tests, minutes each) last, so one worker ran alone
# at the end. Files not listed follow in their usual order; a new slow file belongs here.
FILE_SECONDS = {"test_stack": 310, "test_browser": 289, "test_robomimic_env": 223, "test_fault_tolerance": 208,
                "test_lerobot_policy": 127, "test_demos": 125, "test_score_search": 84, "test_policies": 77,
                "test_methods": 60, "test_dagster_policies": 53, "test_dagster_demos": 45, "test_bc_with_nav": 41,
                "test_gpu_lane": 40, "test_report_and_main_job": 40, "test_occupancy": 39, "test_feature_bank": 36,
                "test_kitchen_env": 33, "test_dagster_kitchen_scenes": 25}


def pytest_collection_modifyitems(items):
    """Test files heaviest first (``FILE_SECONDS``); a file's tests keep their order."""
    items.sort(key=lambda item: -FILE_SECONDS.get(Path(str(item.path)).stem, 0))


@pytest.fixture(scope="session")
def scenes():
    """Canonical scene specs, built once per test session."""
    cache = {}

    def get(key):
        if key not in cache:
            cache[key] = scene_for_key(key)
        return cache[key]

    return get


@pytest.fixture()
def tmp_lake(tmp_path, monkeypatch):
    root = tmp_path / "lake"
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(root))
    return root


@pytest.fixture()
def reference_ply():
    """A writer of splat parameters as the reference 3DGS code writes a .ply: SH degree 3 (small view-dependent
    terms), no normals, no label channel, no header comments; ``shift`` moves every Gaussian (another frame)."""
    import numpy as np

    def write(params, path, shift=(0.0, 0.0, 0.0)):
        from mobipi_pipeline.splats.ply import SH_C0

        p = {k: v.detach().numpy().astype(np.float32) for k, v in params.items()}
        n = len(p["means"])
        rest = np.random.default_rng(1).normal(0, 0.01, (n, 45)).astype(np.float32)
        cols = [p["means"] + np.float32(shift), (1 / (1 + np.exp(-p["colors"])) - 0.5) / SH_C0, rest,
                p["opacities"][:, None], p["scales"], p["quats"]]
        names = (["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(45)]
                 + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
        head = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n" + "".join(f"property float {m}\n" for m in names)
        path.write_bytes((head + "end_header\n").encode() + np.concatenate(cols, 1).astype("<f4").tobytes())
        return path

    return write


@pytest.fixture()
def imported_policy(tmp_path, monkeypatch):
    """Materialises smoke's benchmarked policy asset (bet_policy, close_door) through Dagster under a profile
    ``name`` whose policy_files names ``file``; returns its metadata and the lake's checkpoint folder."""
    import dataclasses

    import dagster as dg

    from mobipi_pipeline import profiles
    from mobipi_pipeline.assets.policies import bet_policy
    from mobipi_pipeline.resources import DataLakeResource, MlflowTracking

    def run(name, file):
        prof = dataclasses.replace(profiles.PROFILES["smoke"], name=name, policy_files=(f"close_door={file}",))
        monkeypatch.setitem(profiles.PROFILES, name, prof)
        assert prof.tag != dataclasses.replace(prof, policy_files=()).tag
        res = {"data_lake": DataLakeResource(root=str(tmp_path), profile=name),
               "mlflow": MlflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}",
                                        data_lake_root=str(tmp_path))}
        with dg.instance_for_test() as instance:
            result = dg.materialize([bet_policy], partition_key="close_door", resources=res, instance=instance)
        assert result.success
        md = result.asset_materializations_for_node("bet_policy")[0].metadata
        return md, tmp_path / name / "bet_policy" / "close_door" / "checkpoint"

    return run
