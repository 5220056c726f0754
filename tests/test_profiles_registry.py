import dataclasses
import json
import re

import pytest

from mobipi_pipeline import scene_registry
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.profiles import PROFILES, get_profile


def test_profiles(monkeypatch):
    assert set(PROFILES) == {"smoke", "small", "oracle", "paper"}
    monkeypatch.delenv("MOBIPI_PROFILE", raising=False)
    assert get_profile().name == "smoke"
    monkeypatch.setenv("MOBIPI_PROFILE", "small")
    assert get_profile().name == "small"
    assert get_profile("paper").demos_per_task == 300
    assert get_profile("paper").search_init == 2500
    with pytest.raises(InputError, match="unknown profile 'huge'.*smoke, small, oracle, paper"):
        get_profile("huge")


def test_evaluation_horizons_per_profile():
    # smoke cuts its episodes to 80 % of the reference horizons (CPU time); small and paper keep 500 / 800
    assert (get_profile("smoke").eval_horizon(500), get_profile("smoke").eval_horizon(800)) == (400, 640)
    for name in ("small", "paper"):
        assert (get_profile(name).eval_horizon(500), get_profile(name).eval_horizon(800)) == (500, 800)
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="profile 'x': eval_horizon_scale must be in"):
            dataclasses.replace(get_profile("smoke"), name="x", eval_horizon_scale=bad)


def test_the_oracle_profile_scores_with_the_simulator_and_splats_nothing():
    from mobipi_pipeline.benchmark.methods import profile_methods
    from mobipi_pipeline.main_job import plan
    from mobipi_pipeline.profiles import ALL_TASKS

    oracle = get_profile("oracle")
    assert oracle.score_renderer == "simulator" and oracle.tasks == ALL_TASKS and len(oracle.test_scenes) == 5
    assert oracle.renderer_label.startswith("oracle reconstruction")
    assert get_profile("smoke").renderer_label == "splat"
    assert len(oracle.test_scenes) * oracle.eval_seeds * oracle.eval_episodes >= 20  # episodes a method a task
    assert set(profile_methods(oracle)) == {"mobipi", "policy_default", "policy_perturb_5cm", "nav_to_object",
                                            "random_valid", "mobipi_no_kid", "mobipi_no_kobj", "mobipi_no_kcol"}
    steps = plan(oracle, tasks=["close_drawer"], scenes=["test-2"])
    assert "scene_splats" not in {s.asset for s in steps}
    search = next(s for s in steps if s.asset == "pose_optimisation_runs")
    assert search.partition == "test-2|close_drawer" and all(a != "scene_splats" for a, _ in search.upstream)
    assert ("scene_splats", "test-0") in [(s.asset, s.partition) for s in plan(get_profile("smoke"))]
    with pytest.raises(InputError, match=r"--tasks 'open_fridge': not a task of this profile; valid: close_door"):
        plan(oracle, tasks=["open_fridge"])


def test_a_profile_with_an_unknown_renderer_or_an_arm_over_the_simulator_is_refused():
    with pytest.raises(InputError, match=r"score renderer in profile 'x' 'nerf'; valid choices: splat, simulator"):
        dataclasses.replace(get_profile("oracle"), name="x", score_renderer="nerf")
    with pytest.raises(InputError, match="simulator renderer shows the robot itself"):
        dataclasses.replace(get_profile("oracle"), name="x", score_robot_layer=True)
    with pytest.raises(InputError, match=r"scan heading in profile 'x' 'spiral'"):
        dataclasses.replace(get_profile("smoke"), name="x", scan_heading="spiral")


def test_extra_scenes_file(tmp_path, monkeypatch):
    f = tmp_path / "scenes.json"
    monkeypatch.setenv("MOBIPI_SCENES_FILE", str(f))
    assert scene_registry.scene_keys()[-1] == "test-4"
    key = scene_registry.add_scene(31, 4242, key="my-kitchen")
    assert json.loads(f.read_text()) == {"my-kitchen": {"layout_seed": 31, "style_seed": 4242}}
    assert scene_registry.scene_keys()[-1] == "my-kitchen"
    assert scene_registry.load_scene(key).layout_seed == 31
    with pytest.raises(InputError):
        scene_registry.add_scene(1, 2, key="train-0")
    f.write_text("[1, 2]")
    with pytest.raises(InputError, match="malformed"):
        scene_registry.extra_scenes()
    # keys written by hand become partitions and lake folders: a path is refused when the file is read
    for key in ("../../x", "a/b", ".."):
        f.write_text(json.dumps({key: {"layout_seed": 1, "style_seed": 2}}))
        with pytest.raises(InputError, match=rf"scenes file .*: scene key '{re.escape(key)}' must be lowercase"):
            scene_registry.scene_keys()
    monkeypatch.setenv("MOBIPI_SCENES_FILE", str(tmp_path))
    with pytest.raises(InputError, match=r"scenes file .* is not a file"):
        scene_registry.extra_scenes()


def test_smoke_runs_enough_episodes_of_the_methods_its_report_compares():
    from mobipi_pipeline.benchmark.methods import method_names, profile_methods

    smoke = get_profile("smoke")
    assert set(profile_methods(smoke)) == {"mobipi", "policy_default", "nav_to_object", "random_valid"}
    assert len(smoke.test_scenes) * smoke.eval_seeds * smoke.eval_episodes >= 8  # episodes per method
    assert profile_methods(get_profile("paper")) == method_names()  # every method, ablations and BC w/ Nav included
    # small: Mobi-pi and the four baselines (BC w/ Nav's 500 mobile demos a task and the score ablations' searches
    # would not fit its 20 minutes; the ablations run in oracle)
    assert set(profile_methods(get_profile("small"))) == {"mobipi", "policy_default", "policy_perturb_5cm",
                                                          "nav_to_object", "random_valid"}
    assert {"mobipi_no_kid", "mobipi_no_kobj", "mobipi_no_kcol"} <= set(profile_methods(get_profile("oracle")))
    with pytest.raises(InputError, match="runs no placement method"):
        profile_methods(dataclasses.replace(smoke, methods=()))


def test_a_profile_trains_the_policy_it_evaluates():
    with pytest.raises(InputError, match="policy_algo 'diffusion' is not among policy_algos"):
        dataclasses.replace(get_profile("smoke"), name="x", policy_algo="diffusion", policy_algos=("bet",))
    with pytest.raises(InputError, match="unknown policy algorithm in profile 'x' 'gpt'"):
        dataclasses.replace(get_profile("smoke"), name="x", policy_algos=("bet", "gpt"))


def test_a_profile_names_a_known_search_acquisition():
    from mobipi_pipeline.search.pipeline import SearchBudget

    with pytest.raises(InputError, match="unknown search acquisition in profile 'x' 'ei'; valid choices: qucb, greedy_ucb"):
        dataclasses.replace(get_profile("smoke"), name="x", search_acquisition="ei")
    for name in ("smoke", "small", "paper"):
        p = get_profile(name)
        assert SearchBudget.of(p).acquisition == p.search_acquisition
    with pytest.raises(InputError, match="unknown search acquisition 'ei'"):
        SearchBudget(10, 1, 5, acquisition="ei")


def test_a_profile_names_a_known_search_refinement():
    from mobipi_pipeline.search.pipeline import SearchBudget

    with pytest.raises(InputError, match="unknown search refinement in profile 'x' 'nm'; valid choices: compass, "
                                         "trust_region"):
        dataclasses.replace(get_profile("smoke"), name="x", search_refinement="nm")
    for name in ("smoke", "small", "paper"):
        p = get_profile(name)
        assert SearchBudget.of(p).refinement == p.search_refinement
    assert SearchBudget.coerce((10, 1, 5, 2, True, "greedy_ucb", "trust_region")).refinement == "trust_region"
    with pytest.raises(InputError, match="unknown search refinement 'nm'"):
        SearchBudget(10, 1, 5, refinement="nm")


def test_feasibility_sweep_test_episodes_default_to_the_evaluation_count():
    small = dataclasses.replace(get_profile("small"), name="x", feasibility_test_episodes=None)
    assert get_profile("small").feasibility_test_count == 2  # (set: policy_default measures the pose's 40)
    assert small.feasibility_test_count == small.eval_episodes * small.eval_seeds
    assert dataclasses.replace(small, name="x", feasibility_test_episodes=1).feasibility_test_count == 1
    assert dataclasses.replace(small, name="x", feasibility_test_episodes=0).feasibility_test_count == 0
    with pytest.raises(ValueError, match="profile 'x': feasibility_test_episodes must be >= 0"):
        dataclasses.replace(small, name="x", feasibility_test_episodes=-1)
