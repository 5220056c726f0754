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
    # the partitions are the loaded profile's (smoke here): its four kitchens and one task, not 10 x 5
    parts = defs.resolve_assets_def("kitchen_scenes").partitions_def.get_partition_keys()
    assert parts[:4] == ["train-0", "train-1", "test-0", "test-1"] and not {"train-2", "test-2"} & set(parts)
    assert defs.resolve_assets_def("mimicgen_demos").partitions_def.get_partition_keys() == ["close_door"]
    # searches and evaluation episodes offer only rooms the policy was not trained in
    for name in ("pose_optimisation_runs", "evaluation_runs"):
        keys = defs.resolve_assets_def(name).partitions_def.get_partition_keys()
        scenes = {k.keys_by_dimension["scene"] for k in keys}
        assert {"test-0", "test-1"} <= scenes and not any(s.startswith("train-") for s in scenes), name
        # each reads its own scene's partition of the per-scene assets, and its task's of the per-task ones
        a = defs.resolve_assets_def(name)
        down = a.partitions_def.subset_with_partition_keys([dg.MultiPartitionKey({"scene": "test-1", "task": "close_door"})])
        for dep in a.asset_deps[a.key]:
            up = defs.resolve_assets_def(dep.to_user_string()).partitions_def
            if up is None or dep.to_user_string() == "pose_optimisation_runs":
                continue
            got = a.get_partition_mapping(dep).get_upstream_mapped_partitions_result_for_partitions(
                down, a.partitions_def, up).partitions_subset.get_partition_keys()
            assert set(got) <= {"test-1", "close_door"} and len(set(got)) == 1, (name, dep, got)


def test_materialize_in_process(tmp_path):
    lake = tmp_path / "lake"
    with dg.instance_for_test() as instance:
        res = dg.materialize([kitchen_scenes, kitchen_scene_training_poses], partition_key="test-1",
                             resources={"data_lake": DataLakeResource(root=str(lake), profile="smoke")}, instance=instance)
        assert res.success
        checks = res.get_asset_check_evaluations()
        assert len(checks) == 1 and checks[0].passed
        md = res.asset_materializations_for_node("kitchen_scenes")[0].metadata
        assert md["training_poses_ok"].value == 5
        assert "](data:image/png;base64," in md["images"].value and "<img" not in md["images"].value  # markdown: the UI renders it
    out = lake / "smoke" / "kitchen_scenes" / "test-1"
    assert {p.name for p in out.iterdir()} >= {"spec.json", "scene.xml", "topdown.png", "views", "manifest.json"}
    assert len(list((out / "views").glob("*.png"))) == 5
    spec = json.loads((out / "spec.json").read_text())
    assert spec["key"] == "test-1"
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


def test_partitions_follow_the_profile_and_an_outside_one_is_refused_by_name(tmp_path):
    """A code location loaded at small offers small's 10 kitchens and 2 tasks (and an added scene, in every
    profile); smoke's refuses small's test-3 in one line that names the profiles that have it."""
    scenes = tmp_path / "scenes.json"
    scenes.write_text(json.dumps({"my-room": {"layout_seed": 3, "style_seed": 4}}))
    env = dict(os.environ, MOBIPI_PROFILE="small", MOBIPI_SCENES_FILE=str(scenes), PYTHONWARNINGS="ignore")
    code = ("import json; from mobipi_pipeline.definitions import defs; "
            "keys = lambda a: [str(k) for k in defs.resolve_assets_def(a).partitions_def.get_partition_keys()]; "
            "print(json.dumps({a: keys(a) for a in ('kitchen_scenes', 'mimicgen_demos', 'evaluation_runs')}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    keys = json.loads(out.stdout.strip().splitlines()[-1])
    assert keys["kitchen_scenes"] == [f"train-{i}" for i in range(5)] + [f"test-{i}" for i in range(5)] + ["my-room"]
    assert keys["mimicgen_demos"] == ["close_drawer", "turn_on_stove"]
    assert len(keys["evaluation_runs"]) == 12 and "my-room|turn_on_stove" in keys["evaluation_runs"]
    assert not any(k.startswith("train-") for k in keys["evaluation_runs"])
    env.update(MOBIPI_PROFILE="smoke", MOBIPI_DATA_LAKE=str(tmp_path / "lake"), DAGSTER_HOME=str(tmp_path / "home"))
    mobipi = Path(sys.executable).with_name("mobipi")
    r = subprocess.run([str(mobipi), "materialize", "kitchen_scenes", "--partition", "test-3"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr[-2000:]
    assert "'test-3': not one of profile smoke's partitions of kitchen_scenes" in r.stderr
    assert r.stderr.rstrip().endswith("profiles that have it: small, oracle, paper (--profile)"), r.stderr
    assert not (tmp_path / "lake" / "smoke" / "kitchen_scenes").exists()
