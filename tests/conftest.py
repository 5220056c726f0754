import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from mobipi_pipeline.sim.layout import scene_for_key  # noqa: E402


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
