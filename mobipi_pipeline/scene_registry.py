"""Which scenes exist: the ten canonical kitchens plus user-added procedural scenes.

Extra scenes live in a JSON file (``scenes.json`` in the project folder, or ``$MOBIPI_SCENES_FILE``)::

    {"my-kitchen": {"layout_seed": 7, "style_seed": 123}}

``mobipi scenes add`` writes it; the Dagster code location reads it when it loads, so new scenes become new
partitions without code changes. Keys of the form ``proc-l<L>-s<S>`` always work in the library and CLI.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.io.data_lake import PROJECT_ROOT, atomic_write_bytes
from mobipi_pipeline.sim.layout import CANONICAL_SCENES, procedural_key, scene_for_key
from mobipi_pipeline.sim.scene_spec import SceneSpec

_KEY = re.compile(r"^[a-z0-9][a-z0-9_\-]{0,62}$")
_KEY_RULE = "must be lowercase letters, digits, '_' or '-' (at most 63)"


def scenes_file() -> Path:
    env = os.environ.get("MOBIPI_SCENES_FILE")
    return Path(env).expanduser() if env else PROJECT_ROOT / "scenes.json"


def extra_scenes() -> dict[str, tuple[int, int]]:
    path = scenes_file()
    if not path.exists():
        return {}
    if not path.is_file():
        raise InputError(f"scenes file {path} is not a file (MOBIPI_SCENES_FILE names the JSON file of extra scenes)")
    try:
        raw = json.loads(path.read_text())
        scenes = {k: (int(v["layout_seed"]), int(v["style_seed"])) for k, v in raw.items()}
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError, OSError) as e:
        raise InputError(f"scenes file {path} is malformed ({e}); expected {{key: {{layout_seed, style_seed}}}}") from e
    # a key becomes a partition and a folder of the lake: one written by hand must be a name, not a path
    bad = [k for k in scenes if not _KEY.match(k)]
    if bad:
        raise InputError(f"scenes file {path}: scene key {bad[0]!r} {_KEY_RULE}")
    return scenes


def scene_keys() -> list[str]:
    return list(CANONICAL_SCENES) + sorted(k for k in extra_scenes() if k not in CANONICAL_SCENES)


def profile_scene_keys(profile) -> list[str]:
    """A profile's kitchens (its training and test layouts, in canonical order), then every added scene: the
    scene partitions of a code location loaded at that profile."""
    own = {*profile.train_scenes, *profile.test_scenes}
    return [k for k in scene_keys() if k in own or k not in CANONICAL_SCENES]


def profiles_with(scene: str | None = None, task: str | None = None) -> list[str]:
    """The profiles whose partitions include ``scene`` and ``task`` (either may be left out)."""
    from mobipi_pipeline.profiles import PROFILES

    return [n for n, p in PROFILES.items() if (scene is None or scene in profile_scene_keys(p))
            and (task is None or task in p.tasks)]


def load_scene(key: str) -> SceneSpec:
    return scene_for_key(key, extra_scenes())


def add_scene(layout_seed: int, style_seed: int, key: str | None = None) -> str:
    if layout_seed < 0 or style_seed < 0:
        raise InputError(f"seeds must be non-negative, got layout {layout_seed}, style {style_seed}")
    key = key or procedural_key(layout_seed, style_seed)
    if not _KEY.match(key):
        raise InputError(f"scene key {key!r} {_KEY_RULE}")
    if key in CANONICAL_SCENES:
        raise InputError(f"scene key {key!r} is a canonical scene")
    extra = extra_scenes()
    extra[key] = (int(layout_seed), int(style_seed))
    data = {k: {"layout_seed": v[0], "style_seed": v[1]} for k, v in sorted(extra.items())}
    atomic_write_bytes(scenes_file(), (json.dumps(data, indent=2) + "\n").encode())
    return key
