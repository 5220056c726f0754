"""The kitchen_scenes asset and its check, through a real Dagster instance (in-process and the real CLI)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import dagster as dg

from mobipi_pipeline.assets.kitchen_scenes import kitchen_scene_training_poses, kitchen_scenes
from mobipi_pipeline.definitions import defs
from mobipi_pipeline.resources import DataLakeResource

ROOT = Path(__file__).resolve().parents[1]


def test_definitions_graph():
    repo = defs.get_repository_def()
    keys = {k.to_user_string() for k in repo.asset_graph.get_all_asset_keys()}
    assert {"kitchen_scenes", "mimicgen_demos", "scene_scans", "occupancy_maps", "scene_splats", "dino_feature_banks"} <= keys
    checks = {c.name for c in repo.asset_graph.asset_check_keys}
    assert {"kitchen_scene_training_poses", "mimicgen_demos_replay"} <= checks
    parts = defs.resolve_assets_def("kitchen_scenes").partitions_def.get_partition_keys()
    assert parts[:5] == [f"train-{i}" for i in range(5)] and "test-4" in parts
    # searches and evaluation episodes offer only rooms the policy was not trained in
    for name in ("pose_optimisation_runs", "evaluation_runs"):
        keys = defs.resolve_assets_def(name).partitions_def.get_partition_keys()
        scenes = {k.keys_by_dimension["scene"] for k in keys}
        assert {f"test-{i}" for i in range(5)} <= scenes and not any(s.startswith("train-") for s in scenes), name
        # each reads its own scene's partition of the per-scene assets, and its task's of the per-task ones
        a = defs.resolve_assets_def(name)
        down = a.partitions_def.subset_with_partition_keys([dg.MultiPartitionKey({"scene": "test-2", "task": "close_door"})])
        for dep in a.asset_deps[a.key]:
            up = defs.resolve_assets_def(dep.to_user_string()).partitions_def
            if up is None or dep.to_user_string() == "pose_optimisation_runs":
                continue
            got = a.get_partition_mapping(dep).get_upstream_mapped_partitions_result_for_partitions(
                down, a.partitions_def, up).partitions_subset.get_partition_keys()
            assert set(got) <= {"test-2", "close_door"} and len(set(got)) == 1, (name, dep, got)


def test_materialize_in_process(tmp_path):
    lake = tmp_path / "lake"
    with dg.instance_for_test() as instance:
        res = dg.materialize([kitchen_scenes, kitchen_scene_training_poses], partition_key="test-3",
                             resources={"data_lake": DataLakeResource(root=str(lake), profile="smoke")}, instance=instance)
        assert res.success
        checks = res.get_asset_check_evaluations()
        assert len(checks) == 1 and checks[0].passed
        md = res.asset_materializations_for_node("kitchen_scenes")[0].metadata
        assert md["training_poses_ok"].value == 5
        assert "](data:image/png;base64," in md["images"].value and "<img" not in md["images"].value  # markdown: the UI renders it
    out = lake / "smoke" / "kitchen_scenes" / "test-3"
    assert {p.name for p in out.iterdir()} >= {"spec.json", "scene.xml", "topdown.png", "views", "manifest.json"}
    assert len(list((out / "views").glob("*.png"))) == 5
    spec = json.loads((out / "spec.json").read_text())
    assert spec["key"] == "test-3"
    assert not (lake / "smoke" / ".tmp").exists() or not any((lake / "smoke" / ".tmp").iterdir())


def test_dagster_cli_materialize(tmp_path):
    env = dict(os.environ, MOBIPI_DATA_LAKE=str(tmp_path / "lake"), DAGSTER_HOME=str(tmp_path / "home"), MOBIPI_PROFILE="smoke")
    (tmp_path / "home").mkdir()
    dagster = Path(sys.executable).with_name("dagster")
    proc = subprocess.run([str(dagster), "asset", "materialize", "-m", "mobipi_pipeline.definitions",
                           "--select", "kitchen_scenes", "--partition", "train-0"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "lake" / "smoke" / "kitchen_scenes" / "train-0" / "scene.xml").exists()
    with dg.DagsterInstance.from_config(str(tmp_path / "home")) as instance:
        recs = instance.get_event_records(dg.EventRecordsFilter(event_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION))
        evals = [r.event_log_entry.dagster_event.event_specific_data for r in recs]
        assert evals and all(e.passed for e in evals), evals
