import json

import pytest

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.sim.layout import (CANONICAL_SCENES, SHAPES, TEST_SCENES, TRAIN_SCENES, generate_scene,
                                        procedural_key, scene_for_key, seeds_for_key)
from mobipi_pipeline.sim.mjcf import scene_to_mjcf
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.tasks import TASKS


def test_same_seeds_give_byte_identical_mjcf():
    a = scene_to_mjcf(generate_scene(123, 456))
    b = scene_to_mjcf(generate_scene(123, 456))
    assert a == b
    assert a.encode() == b.encode()


def test_different_seeds_differ():
    base = scene_to_mjcf(generate_scene(123, 456))
    assert scene_to_mjcf(generate_scene(124, 456)) != base  # layout
    other_style = generate_scene(123, 457)
    assert scene_to_mjcf(other_style) != base
    # a style change keeps the layout
    same_layout = generate_scene(123, 456)
    assert [(f.name, f.x, f.y, f.width) for f in other_style.fixtures] == [(f.name, f.x, f.y, f.width) for f in same_layout.fixtures]


def test_spec_round_trips_through_json(scenes):
    spec = scenes("train-1")
    again = SceneSpec.from_json(spec.to_json())
    assert again == spec
    assert scene_to_mjcf(again) == scene_to_mjcf(spec)


def test_canonical_scenes_cover_shapes_and_fixtures(scenes):
    shapes = set()
    for key in CANONICAL_SCENES:
        spec = scenes(key)
        shapes.add(spec.shape)
        kinds = {f.kind for f in spec.fixtures}
        assert {"sink", "stove", "microwave", "drawer_cabinet", "door_cabinet", "wall_cabinet"} <= kinds, key
        assert set(spec.targets) == set(TASKS)
        stove = spec.fixtures_of("stove")[0]
        assert len([j for j in stove.joints if "knob" in j.name]) == 6
        for f in spec.fixtures:  # inside the floor
            assert 0 <= f.x <= spec.width and 0 <= f.y <= spec.depth, (key, f.name)
    assert shapes == set(SHAPES)


def test_test_scenes_unseen_in_training():
    train = [CANONICAL_SCENES[k] for k in TRAIN_SCENES]
    test = [CANONICAL_SCENES[k] for k in TEST_SCENES]
    assert not {l for l, _ in train} & {l for l, _ in test}
    assert not {s for _, s in train} & {s for _, s in test}


def test_procedural_keys_and_bad_keys():
    assert seeds_for_key(procedural_key(7, 9)) == (7, 9)
    spec = scene_for_key("proc-l7-s9")
    assert spec.layout_seed == 7 and spec.style_seed == 9
    with pytest.raises(InputError, match="unknown scene 'nope'.*train-0"):
        scene_for_key("nope")
    with pytest.raises(InputError):
        generate_scene(-1, 3)


def test_scene_spec_rejects_malformed(tmp_path):
    bad = tmp_path / "spec.json"
    bad.write_text(json.dumps({"key": "x"}))
    with pytest.raises(InputError, match="malformed"):
        SceneSpec.load(bad)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        SceneSpec.load(bad)


def test_every_training_pose_sits_on_the_same_side_of_its_fixture(scenes):
    """The demos' base pose relative to the target fixture is the same in every layout: for the drawer, beside
    it on the fixture's local -x side (it used to switch sides where one was blocked)."""
    import numpy as np

    from mobipi_pipeline.sim.geometry import wrap_angle
    from mobipi_pipeline.sim.tasks import training_base_pose

    for task in TASKS:
        local = []
        for key in CANONICAL_SCENES:
            spec = scenes(key)
            f = spec.fixture(spec.targets[task])
            p = training_base_pose(spec, task)
            c, s = np.cos(f.yaw), np.sin(f.yaw)
            dx, dy = p[0] - f.x, p[1] - f.y
            local.append((c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(p[2] - f.yaw))))
        local = np.asarray(local)
        assert np.all(np.abs(local[:, 2] - np.pi / 2) < 1e-6), task  # facing the fixture
        if task == "close_drawer":
            assert np.all(local[:, 0] < -0.3), local[:, 0]
        else:
            assert np.ptp(local[:, 0]) < 1e-6 and np.ptp(local[:, 1]) < 1e-6, (task, local)


def test_a_layout_that_cannot_host_a_training_pose_is_rejected_with_the_reason():
    # layout seed 2's first draw blocks the drawer's training pose: one attempt only -> the error says so
    with pytest.raises(InputError, match=r"layout seed 2: .*training-relative pose \(blocked: close_drawer in 1\)"):
        generate_scene(2, 0, max_attempts=1)
    spec = generate_scene(2, 0)  # the next draw hosts every task
    assert spec.layout_seed == 2
