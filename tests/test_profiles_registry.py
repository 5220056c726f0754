import dataclasses
import json
import os
import re
from pathlib import Path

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


@pytest.fixture
def file_profiles(monkeypatch):
    """Profile files read in a test leave this process's registry as they found it: every name a test's files
    registered goes again (a "policy" profile left behind once changed another file's list of valid profiles
    on the same worker)."""
    from mobipi_pipeline import profiles

    monkeypatch.setattr(profiles, "_FILES", {})
    before = dict(PROFILES)
    yield profiles
    PROFILES.clear()
    PROFILES.update(before)


def test_a_profile_file_sets_fields_over_its_base_and_travels_as_its_path(tmp_path, file_profiles):
    import subprocess
    import sys

    path = tmp_path / "quick.toml"
    path.write_text('base = "smoke"\nsplat_steps = 60\nfeasibility_sigmas = [0, 0.1]\neval_horizon_scale = 1\n'
                    'score_robot_layer = false\n')
    p = get_profile(str(path))
    smoke = PROFILES["smoke"]
    assert (p.name, p.splat_steps, p.feasibility_sigmas, p.eval_horizon_scale) == ("quick", 60, (0.0, 0.1), 1.0)
    assert not p.score_robot_layer and p.tasks == smoke.tasks and p.search_init == smoke.search_init
    assert p.tag.startswith("quick-") and p.tag != smoke.tag  # its own code versions: a lake of its own
    assert PROFILES["quick"] is p and get_profile("quick") is p and get_profile(str(path)) is p
    assert file_profiles.profile_ref(p) == str(path.resolve()) and file_profiles.profile_ref(smoke) == "smoke"
    # a process the run starts knows the profile by name from MOBIPI_PROFILE's path
    code = "from mobipi_pipeline.profiles import get_profile as g; p = g('quick'); print(p.name, p.splat_steps)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "MOBIPI_PROFILE": str(path)},
                         capture_output=True, text=True, check=True).stdout
    assert out.split() == ["quick", "60"]
    assert p.description == "quick.toml over smoke: splat_steps = 60, feasibility_sigmas = (0.0, 0.1), " \
                            "eval_horizon_scale = 1.0, score_robot_layer = False"
    # the command line takes the path: the plan (nothing runs) counts the file's splat steps
    plan = subprocess.run([str(Path(sys.executable).with_name("mobipi")), "run", "--plan", "--profile", str(path)],
                          env={**os.environ, "MOBIPI_DATA_LAKE": str(tmp_path / "lake"),
                               "DAGSTER_HOME": str(tmp_path / "home")}, capture_output=True, text=True)
    assert plan.returncode == 0, plan.stderr
    assert "profile quick (quick.toml over smoke: splat_steps = 60" in plan.stdout and "60 splat steps" in plan.stdout
    # a scene's splat imported from a standard 3DGS file: a table, paths from the file's folder
    (tmp_path / "scans").mkdir()
    (tmp_path / "scans" / "room.ply").write_bytes(b"ply\n")
    imp = tmp_path / "imported.toml"
    imp.write_text('[splat_files]\ntest-1 = "scans/room.ply"\n')
    r = get_profile(str(imp))
    assert r.splat_files == (f"test-1={tmp_path / 'scans' / 'room.ply'}",)
    assert r.splat_file("test-1") == str(tmp_path / "scans" / "room.ply") and r.splat_file("test-0") is None
    assert r.tag != p.tag and smoke.tag == dataclasses.replace(smoke, splat_files=()).tag
    # mobipi run's ledger stamps the file's content: rewritten under the same path, test-1's splat is made again
    from mobipi_pipeline.io.manifest import file_sha256
    from mobipi_pipeline.main_job import Ledger, expected_inputs, outside_inputs, plan

    step = next(s for s in plan(r) if (s.asset, s.partition) == ("scene_splats", "test-1"))
    other = next(s for s in plan(r) if (s.asset, s.partition) == ("scene_splats", "test-0"))
    assert outside_inputs(r, other) == [] and len(outside_inputs(r, step)) == 1
    ledger = Ledger(tmp_path / "ledger")
    for a, part in step.upstream:
        ledger.put(a, part, {"stamp": "s"})
    before = expected_inputs(step, "v", ledger, outside_inputs(r, step))
    assert before == expected_inputs(step, "v", ledger, outside_inputs(r, step))
    (tmp_path / "scans" / "room.ply").write_bytes(b"ply\nother\n")
    assert expected_inputs(step, "v", ledger, outside_inputs(r, step)) != before
    (tmp_path / "scans" / "room.ply").unlink()
    with pytest.raises(InputError, match=r"profile imported: splat_files' test-1 = .*room.ply: no such file"):
        outside_inputs(r, step)
    # a task's policy imported from another library's checkpoint: the same table, its file stamped the same way
    (tmp_path / "model.pth").write_bytes(b"weights")
    pol = tmp_path / "policy.toml"
    pol.write_text('[policy_files]\nclose_door = "model.pth"\n')
    m = get_profile(str(pol))
    assert m.policy_file("close_door") == str(tmp_path / "model.pth") and m.tag != p.tag
    step = next(s for s in plan(m) if (s.asset, s.partition) == (f"{m.policy_algo}_policy", "close_door"))
    assert outside_inputs(m, step) == [f"file:{tmp_path / 'model.pth'}:{file_sha256(tmp_path / 'model.pth')}"]
    # a name of its own
    other = tmp_path / "other.toml"
    other.write_text('base = "small"\nname = "tweak"\neval_seeds = 1\n')
    q = get_profile(str(other))
    assert (q.name, q.eval_seeds, q.demos_per_task) == ("tweak", 1, PROFILES["small"].demos_per_task)


@pytest.mark.parametrize("text, message", [
    ("splat_step = 3\n", r"unknown profile field 'splat_step' \(did you mean 'splat_steps'\?\)"),
    ('splat_steps = "3"\n', r"splat_steps = '3': must be an int$"),
    ("splat_steps = true\n", r"splat_steps = True: must be an int$"),
    ("splat_init_points = 3.5\n", r"must be an int \(a profile file has no None"),
    ('feasibility_sigmas = ["a"]\n', r"feasibility_sigmas = \['a'\]: must be a list of float values"),
    ('base = "huge"\n', r"base = 'huge': not a built-in profile \(one of smoke, small, oracle, paper\)"),
    ('name = "smoke"\n', r"name = 'smoke' is a built-in profile's"),
    ('name = "a/b"\n', r"name = 'a/b': must be letters, digits"),
    ('search_acquisition = "ei"\n', r"unknown search acquisition in profile 'quick' 'ei'"),
    ("eval_horizon_scale = 2.0\n", r"eval_horizon_scale must be in \(0, 1\]"),
    ("splat_steps = \n", r"not valid TOML"),
    ('splat_files = ["test-0=a.ply"]\n', r"splat_files must be a table of scene = \"path.ply\""),
    ('[splat_files]\ntest-0 = "room.obj"\n', r"splat_files.test-0 = 'room.obj': not a .ply file"),
    ('[splat_files]\ntest-0 = "missing.ply"\n', r"splat_files.test-0 = 'missing.ply': no such file"),
    ('[splat_files]\ntest-7 = "room.ply"\n', r"unknown scene of splat_files in profile 'quick' 'test-7'; valid"),
    ('[policy_files]\nclose_door = "room.ply"\n', r"policy_files.close_door = 'room.ply': not a .pth file"),
    ('[policy_files]\nclose_door = "gone.pth"\n', r"policy_files.close_door = 'gone.pth': no such file"),
    ('[policy_files]\nclose_drawer = "model.pth"\n', r"unknown task of policy_files in profile 'quick' 'close_drawer'"),
])
def test_a_bad_profile_file_is_one_line_naming_the_file(tmp_path, file_profiles, text, message):
    path = tmp_path / "quick.toml"
    (tmp_path / "room.ply").write_bytes(b"ply\n")  # (what splat_files names; the import reads it, not the profile)
    (tmp_path / "model.pth").write_bytes(b"weights")
    path.write_text(text)
    with pytest.raises(InputError, match=message) as e:
        get_profile(str(path))
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    assert "quick" not in file_profiles._FILES
    with pytest.raises(InputError, match="no such file"):
        get_profile(str(tmp_path / "missing.toml"))
