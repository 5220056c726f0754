"""Named run profiles, defined in one place: ``smoke`` (2-core CPU, minutes), ``small`` (one GPU, under an
hour), ``oracle`` (the five tasks' table with simulator renders, 2-core CPU in hours) and ``paper`` (the paper's
scale). Chosen by ``MOBIPI_PROFILE`` (default ``smoke``) or ``--profile``.

Every later stage reads its sizes from here, so a profile is the whole description of an experiment's scale.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

from mobipi_pipeline.errors import InputError, unknown_choice
from mobipi_pipeline.features.view_offsets import view_offsets
from mobipi_pipeline.search.acquisitions import ACQUISITIONS, REFINEMENTS

ALL_TASKS = ("close_door", "turn_on_faucet", "turn_on_microwave", "close_drawer", "turn_on_stove")
# what the score K(p) renders candidate views from: the scene's splat (the method), or the simulator itself (an
# oracle reconstruction: the score sees the real room, so the table measures the search and the policy alone)
SCORE_RENDERERS = {"splat": "splat", "simulator": "oracle reconstruction (simulator renders)"}


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    tasks: tuple[str, ...]
    train_scenes: tuple[str, ...]
    test_scenes: tuple[str, ...]
    camera_size: int = 128
    # demos (MimicGen-style): successful demos per task, spread over the training scenes
    demos_per_task: int = 10
    nav_demos_per_task: int = 6      # mobile demos (navigation + manipulation) for bc_with_nav (paper: 5x demos)
    # policies
    policy_train_steps: int = 200
    policy_size: str = "tiny"        # size preset of policies.config (tiny, small, paper)
    policy_algo: str = "bet"         # the policy the benchmark evaluates (bet or diffusion)
    policy_algos: tuple[str, ...] = ("bet", "diffusion")  # the policies `mobipi run` trains (policy_algo among them)
    # scans / splats
    scan_positions: int = 8          # random base positions; x 4 cameras each
    scan_image_size: int = 64
    scan_heading: str = "fixtures"  # each position's cameras turned towards a fixture (scans/scan_poses.py), or
                                     # "random" (the reference's; paper)
    scan_base_camera: bool = False   # a fifth scan camera a position at the base cameras' height and tilt
    scan_task_state: bool = True     # the room scanned as the profile's tasks' episodes find it (their doors and
                                     # drawers open), not at rest (paper: at rest)
    splat_steps: int = 300
    splat_init_points: int | None = 12_000  # random subsample of the scan cloud (None = all points)
    splat_densify: bool = True       # gsplat DefaultStrategy densification (off for tiny CPU splats: it explodes)
    splat_files: tuple[str, ...] = ()  # "scene=/path/room.ply": that scene's splat imported from a standard 3DGS file
                                     # (another tool's reconstruction; splats/import_ply.py) instead of trained. A
                                     # profile file sets it as a table: [splat_files] test-0 = "room.ply"
    policy_files: tuple[str, ...] = ()  # "task=/path/model.pth": that task's benchmarked policy (policy_algo's asset)
                                     # imported from another library's checkpoint (a robomimic .pth, a LeRobot
                                     # pretrained_model folder; policies/foreign.py) instead of trained. A profile
                                     # file: [policy_files] close_door = "model.pth"
    # pose search
    search_init: int = 64
    search_iterations: int = 4
    search_batch: int = 5
    search_refine: int = 6           # local refinement rounds after BO (x search_batch poses; 0 = BO alone). small and
                                     # paper trade BO iterations for them at the same total (paper: 2,500 + 100 x 5)
    search_feasible_init: bool = True  # initial poses drawn inside the view cone and free footprint (paper: uniform)
    search_acquisition: str = "qucb"  # BO's batch acquisition: qucb (BoTorch's MC batch UCB, L-BFGS-B) or greedy_ucb
                                     # (UCB ranked over sampled candidates, the official code's way; search/greedy_ucb.py).
                                     # smoke, small and paper: greedy_ucb (docs/design/search.md)
    search_refinement: str = "compass"  # the refinement's method: compass (compass search) or trust_region (a local
                                     # GP's trust region, search/trust_region.py); smoke, small and paper: trust_region
    score_renderer: str = "splat"    # SCORE_RENDERERS: "simulator" in oracle (no scan is splatted there)
    score_render_size: int = 224     # splat render side for K(p) (the reference's 224; smoke: 112, for CPU time)
    score_robot_layer: bool = False  # the robot's arm pasted over the splat's renders (score/robot_layer.py); on in
                                     # smoke (its searches reached K at the training pose 5 of 8 times, against 2),
                                     # off in small and paper until the GPU table is measured with it
    dino_input_size: int = 224       # DINO's input side for the bank and K_id (the reference's 224: 16 x 16 patches;
                                     # smoke: 112, 8 x 8 patches, four times cheaper on a CPU)
    bank_view_offsets: tuple[float, float] = (0.0, 0.0)  # (cm, deg): each demo's first view also rendered this far
                                     # off its pose, a demo scoring as its best view (features/view_offsets.py)
    # evaluation
    eval_episodes: int = 1           # per test scene and seed
    eval_seeds: int = 1
    eval_horizon_scale: float = 1.0  # evaluation episodes run this share of the reference horizons (500 steps,
                                     # BC w/ Nav 800); smoke: 0.8, as its failed episodes dominate the CPU time
                                     # (close_door's demos take 259-277 steps, its successes 200-300)
    methods: tuple[str, ...] | None = None  # placement methods the benchmark runs (None: every registered one)
    feasibility_sigmas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    feasibility_episodes: int = 2
    feasibility_test_episodes: int | None = None  # the sweep's episodes at each test scene's training-relative pose
                                     # (None: eval_episodes x eval_seeds; smoke: 1, as policy_default measures it)

    def __post_init__(self):
        from mobipi_pipeline.policies.config import ALGOS

        for algo in (self.policy_algo, *self.policy_algos):
            if algo not in ALGOS:
                raise unknown_choice(f"policy algorithm in profile {self.name!r}", algo, ALGOS)
        if self.policy_algo not in self.policy_algos:
            raise InputError(f"profile {self.name!r}: policy_algo {self.policy_algo!r} is not among policy_algos "
                             f"{list(self.policy_algos)}")
        view_offsets(*self.bank_view_offsets)
        from mobipi_pipeline.scans.scan_poses import HEADINGS

        if self.score_renderer not in SCORE_RENDERERS:
            raise unknown_choice(f"score renderer in profile {self.name!r}", self.score_renderer, SCORE_RENDERERS)
        if self.score_renderer == "simulator" and self.score_robot_layer:
            raise InputError(f"profile {self.name!r}: score_robot_layer pastes the arm over splat renders; the "
                             "simulator renderer shows the robot itself")

        if self.scan_heading not in HEADINGS:
            raise unknown_choice(f"scan heading in profile {self.name!r}", self.scan_heading, HEADINGS)
        if self.search_acquisition not in ACQUISITIONS:
            raise unknown_choice(f"search acquisition in profile {self.name!r}", self.search_acquisition, ACQUISITIONS)
        if self.search_refinement not in REFINEMENTS:
            raise unknown_choice(f"search refinement in profile {self.name!r}", self.search_refinement, REFINEMENTS)
        if self.feasibility_test_episodes is not None and self.feasibility_test_episodes < 0:
            raise ValueError(f"profile {self.name!r}: feasibility_test_episodes must be >= 0, got "
                             f"{self.feasibility_test_episodes}")
        scenes = (*self.train_scenes, *self.test_scenes)
        for field, kind, choices, form in (("splat_files", "scene", scenes, "scene=path.ply"),
                                           ("policy_files", "task", self.tasks, "task=model.pth")):
            for entry in getattr(self, field):
                key, sep, path = entry.partition("=")
                if not sep or not path:
                    raise InputError(f"profile {self.name!r}: {field} entry {entry!r} is not '{form}'")
                if key not in choices:
                    raise unknown_choice(f"{kind} of {field} in profile {self.name!r}", key, choices)
        if not 0.0 < self.eval_horizon_scale <= 1.0:
            raise ValueError(f"profile {self.name!r}: eval_horizon_scale must be in (0, 1], got {self.eval_horizon_scale}")

    @property
    def renderer_label(self) -> str:
        """What the score's views are rendered from, in the report's words."""
        return SCORE_RENDERERS[self.score_renderer]

    def eval_horizon(self, reference: int) -> int:
        """The step limit of an evaluation episode whose reference horizon is ``reference``."""
        return max(1, int(round(reference * self.eval_horizon_scale)))

    @property
    def feasibility_test_count(self) -> int:
        """Episodes of the feasibility sweep at each test scene's training-relative pose."""
        if self.feasibility_test_episodes is not None:
            return self.feasibility_test_episodes
        return self.eval_episodes * self.eval_seeds

    def splat_file(self, scene: str) -> str | None:
        """The standard 3DGS file ``scene``'s splat is imported from (``splat_files``), or None: trained."""
        return self._file_of("splat_files", scene)

    def policy_file(self, task: str) -> str | None:
        """Another library's checkpoint ``task``'s benchmarked policy is imported from (``policy_files``), or None."""
        return self._file_of("policy_files", task)

    def _file_of(self, field: str, key: str) -> str | None:
        """The path ``key`` names in a files field (``splat_files``, ``policy_files``: "key=path" entries)."""
        return dict(e.split("=", 1) for e in getattr(self, field)).get(key)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def tag(self) -> str:
        """The profile's name and a digest of its every size: the assets' code versions end with it, so a
        profile re-sized re-makes its own assets and leaves the other profiles' lakes alone."""
        import hashlib
        import json

        fields = {k: v for k, v in self.to_dict().items() if not (k in _DIGEST_IF_SET and not v)}
        digest = hashlib.sha256(json.dumps(fields, sort_keys=True, default=str).encode()).hexdigest()
        return f"{self.name}-{digest[:8]}"


# fields added after lakes were made, in the digest only where set: a profile that leaves them empty keeps its tag
_DIGEST_IF_SET = ("splat_files", "policy_files")

_TRAIN = tuple(f"train-{i}" for i in range(5))
_TEST = tuple(f"test-{i}" for i in range(5))

PROFILES: dict[str, Profile] = {
    "smoke": Profile(
        name="smoke", description="2-core CPU in minutes: one task, two training and two test scenes, tiny sizes, "
                                  "Mobi-pi against the default pose, nav_to_object and random_valid (8 episodes each)",
        tasks=("close_door",), train_scenes=_TRAIN[:2], test_scenes=_TEST[:2], demos_per_task=16,
        # 32 scan positions: the splat's K at the training pose >= 0.9 of the simulator's on test-0..4 (test-4:
        # 0.93, 0.89 at 24). 12 refinement rounds (144 evaluations): on the same splats smoke's searches chose
        # within 3 cm / 3 deg of that pose in 7 of 8, each reaching K there less 0.01; 6 rounds 4 of 8
        policy_train_steps=2_500, scan_positions=32, scan_base_camera=True, splat_steps=400, splat_init_points=20_000, splat_densify=False,
        nav_demos_per_task=4, search_refine=12, search_acquisition="greedy_ucb", search_refinement="trust_region",
        score_render_size=112, dino_input_size=112, eval_episodes=2, eval_seeds=2,
        eval_horizon_scale=0.8, methods=("mobipi", "policy_default", "nav_to_object", "random_valid"),
        policy_algos=("bet",), feasibility_sigmas=(0.0, 0.1), feasibility_test_episodes=1, score_robot_layer=True,
    ),
    "small": Profile(
        name="small", description="one GPU machine in under 20 minutes (mobipi run --plan): two tasks, all scenes, "
                                  "real splats, Mobi-pi and the four baselines, 40 episodes a method a task",
        tasks=("close_drawer", "turn_on_stove"), train_scenes=_TRAIN, test_scenes=_TEST,
        # within 20 minutes on a 16-core GPU machine by the plan (docs/design/pipeline.md, "The plan"): BC w/ Nav
        # (500 mobile demos a task), the Diffusion policy, the 7-sigma x 10 sweep and the score ablations (five
        # searches per start pose: 557-773 s a search step on an H200, 2026-12-24) are the paper profile's; the
        # ablations' table is oracle's. The policy trains 4,000 steps (5,000 took 569-575 s, the plan's critical
        # path; at 5,000 it succeeded 39 of 40 times at the training-relative pose in test-0..4 on both tasks)
        demos_per_task=100, nav_demos_per_task=500, policy_train_steps=4_000, policy_size="small", policy_algos=("bet",),
        scan_positions=100, scan_image_size=256, splat_steps=7_000, splat_init_points=None,
        search_init=1_000, search_iterations=35, search_batch=5, search_refine=15, search_acquisition="greedy_ucb",
        search_refinement="trust_region",
        eval_episodes=4, eval_seeds=2,
        methods=("mobipi", "policy_default", "policy_perturb_5cm", "nav_to_object", "random_valid"),
        feasibility_sigmas=(0.0, 0.1, 0.2, 0.3), feasibility_episodes=3, feasibility_test_episodes=2,
    ),
    "oracle": Profile(
        name="oracle", description="2-core CPU in hours: the five tasks' table with simulator renders in the splat's "
                                   "place (an oracle reconstruction), every baseline and score ablation, 20 "
                                   "episodes a method a task; split it with --tasks",
        tasks=ALL_TASKS, train_scenes=_TRAIN, test_scenes=_TEST, demos_per_task=60, policy_train_steps=6_000,
        policy_algos=("bet",), scan_positions=24, score_renderer="simulator", score_render_size=112, dino_input_size=112,
        search_init=1_000, search_iterations=35, search_batch=5, search_refine=15, search_acquisition="greedy_ucb",
        search_refinement="trust_region", eval_episodes=2, eval_seeds=2,
        methods=("mobipi", "policy_default", "policy_perturb_5cm", "nav_to_object", "random_valid",
                 "mobipi_no_kid", "mobipi_no_kobj", "mobipi_no_kcol"),
        feasibility_sigmas=(0.0, 0.1), feasibility_episodes=2, feasibility_test_episodes=1,
    ),
    "paper": Profile(
        name="paper", description="the paper's scale: 5 tasks, 300 demos, 1,000-view scans, 30k splat steps",
        tasks=ALL_TASKS, train_scenes=_TRAIN, test_scenes=_TEST,
        demos_per_task=300, nav_demos_per_task=1_500, policy_train_steps=100_000, policy_size="paper",
        scan_positions=250, scan_image_size=512, scan_heading="random", scan_task_state=False, splat_steps=30_000,
        splat_init_points=None,
        search_init=2_500, search_iterations=80, search_batch=5, search_refine=20, search_feasible_init=False,
        search_acquisition="greedy_ucb", search_refinement="trust_region",
        eval_episodes=10, eval_seeds=3,
        feasibility_sigmas=(0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30), feasibility_episodes=50,
    ),
}

BUILT_IN: dict[str, Profile] = dict(PROFILES)  # the profiles above (tests and profile files register more)


def profile_choices() -> str:
    """The profiles as a command's help lists them."""
    return ", ".join(f"{n} (default)" if n == "smoke" else n for n in PROFILES) + ", or a profile file (.toml)"


# profiles read from TOML files in this process: name -> the file's absolute path (what MOBIPI_PROFILE carries to
# the processes a run starts, so they read the same file)
_FILES: dict[str, str] = {}
# a field's type by its annotation's text: what a TOML value of it must be
_SCALARS = {"int": (int,), "float": (int, float), "str": (str,), "bool": (bool,)}


def _fits(kind: str, value) -> bool:
    """``value`` (from TOML) is a ``kind`` (int, float, str, bool): a bool is no number here."""
    return isinstance(value, _SCALARS[kind]) and (kind == "bool" or not isinstance(value, bool))


def _field_value(path: str, field: dataclasses.Field, value):
    """``value`` from a profile file as ``field`` holds it (lists to tuples), or an ``InputError``."""
    kind = str(field.type).replace(" ", "")
    optional = kind.endswith("|None")
    kind = kind.removesuffix("|None")
    where = f"{path}: {field.name} = {value!r}"
    if kind.startswith("tuple["):
        inner = kind[len("tuple["):-1].split(",")[0]
        if not isinstance(value, list) or not all(_fits(inner, v) for v in value):
            raise InputError(f"{where}: must be a list of {inner} values")
        return tuple(float(v) if inner == "float" else v for v in value)
    if kind not in _SCALARS:  # (no field of another type today)
        raise InputError(f"{where}: this field is not set from a file")
    if not _fits(kind, value):
        raise InputError(f"{where}: must be {'an' if kind == 'int' else 'a'} {kind}"
                         + (" (a profile file has no None: leave the field out to keep the base's)" if optional else ""))
    return float(value) if kind == "float" else value


def load_profile_file(path: str | os.PathLike) -> Profile:
    """A profile from a TOML file: ``base`` (a built-in profile, default smoke) with the file's fields in its
    place, named ``name`` (default the file's stem: its lake is ``<lake>/<name>``). Registered in ``PROFILES``
    for this process. Any field of :class:`Profile` may be set; an unknown key, a value of the wrong type or a
    name that is a built-in profile's is an ``InputError`` naming the file."""
    import tomllib

    file = Path(path).expanduser().resolve()
    try:
        data = tomllib.loads(file.read_text())
    except FileNotFoundError:
        raise InputError(f"profile file {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"profile file {path}: cannot be read ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"profile file {path}: not valid TOML ({e})") from None
    base_name = data.pop("base", "smoke")
    if base_name not in BUILT_IN:
        raise InputError(f"{path}: base = {base_name!r}: not a built-in profile (one of {', '.join(BUILT_IN)})")
    name = data.pop("name", file.stem)
    if not isinstance(name, str) or not name.replace("_", "").replace("-", "").isalnum():
        raise InputError(f"{path}: name = {name!r}: must be letters, digits, '-' or '_' (it names the lake's folder)")
    if name in BUILT_IN:
        raise InputError(f"{path}: name = {name!r} is a built-in profile's; give the file's profile its own name")
    if name in _FILES and _FILES[name] != str(file):
        raise InputError(f"{path}: profile {name!r} was already read from {_FILES[name]} in this process")
    fields = {f.name: f for f in dataclasses.fields(Profile)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        import difflib

        hint = difflib.get_close_matches(unknown[0], list(fields), n=1)
        raise InputError(f"{path}: unknown profile field {unknown[0]!r}" + (f" (did you mean {hint[0]!r}?)" if hint else ""))
    values = {k: _file_table(path, file, k, v) if k in FILE_TABLES else _field_value(str(path), fields[k], v)
              for k, v in data.items()}
    if "description" not in values:  # what it changes, not its base's words
        changed = ", ".join(f"{k} = {v}" for k, v in values.items()) or "nothing changed"
        values["description"] = f"{file.name} over {base_name}: {changed}"
    try:
        profile = dataclasses.replace(BUILT_IN[base_name], name=name, **values)
    except (ValueError, TypeError) as e:
        raise InputError(f"{path}: {e}") from None
    PROFILES[name] = profile
    _FILES[name] = str(file)
    return profile


# a profile file's tables of files: field -> (what a key names, an example entry, the suffix each file must have)
FILE_TABLES = {"splat_files": ("scene", 'test-0 = "room.ply"', ".ply"),
               "policy_files": ("task", 'close_door = "model_epoch_50.pth"', ".pth")}  # or a LeRobot folder


def _file_table(path, file: Path, field: str, table) -> tuple[str, ...]:
    """A profile file's ``[splat_files]`` or ``[policy_files]`` table (key = "a file", relative to the profile
    file's folder) as the field holds it: ("key=/absolute/path", ...); every file must exist, with its suffix."""
    kind, example, suffix = FILE_TABLES[field]
    if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
        raise InputError(f"{path}: {field} must be a table of {kind} = \"path{suffix}\" (e.g. [{field}] {example})")
    out = []
    for key, rel in sorted(table.items()):
        f = (file.parent / Path(rel).expanduser()).resolve()
        if field == "policy_files" and f.is_dir():
            out.append(f"{key}={f}")  # a LeRobot pretrained_model folder (the import checks what it holds)
            continue
        if f.suffix.lower() != suffix:
            raise InputError(f"{path}: {field}.{key} = {rel!r}: not a {suffix} file"
                             + (" or a LeRobot pretrained_model folder" if field == "policy_files" else ""))
        if not f.is_file():
            raise InputError(f"{path}: {field}.{key} = {rel!r}: no such file ({f})")
        out.append(f"{key}={f}")
    return tuple(out)


def _is_file_ref(name: str) -> bool:
    return name.endswith(".toml") or os.sep in name


def profile_ref(profile: Profile) -> str:
    """What ``MOBIPI_PROFILE`` holds for ``profile`` in the processes a run starts: its name, or for a profile
    read from a file that file's path."""
    return _FILES.get(profile.name, profile.name)


def get_profile(name: str | None = None) -> Profile:
    """The named profile, or the one a TOML file path names; else ``$MOBIPI_PROFILE``'s, else ``smoke``. A name
    not registered here is looked up in the file ``$MOBIPI_PROFILE`` names (a run's child processes)."""
    name = name or os.environ.get("MOBIPI_PROFILE") or "smoke"
    if _is_file_ref(name):
        file = str(Path(name).expanduser().resolve())
        known = next((n for n, f in _FILES.items() if f == file), None)
        return PROFILES[known] if known else load_profile_file(name)
    if name not in PROFILES:
        env = os.environ.get("MOBIPI_PROFILE") or ""
        if _is_file_ref(env):
            loaded = get_profile(env)
            if loaded.name == name:
                return loaded
        raise unknown_choice("profile", name, PROFILES)
    return PROFILES[name]
