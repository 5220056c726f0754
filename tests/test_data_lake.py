import pytest

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.io.data_lake import DataLake, atomic_output_dir, default_root


def test_paths_come_from_asset_key_and_partition(tmp_path):
    lake = DataLake(tmp_path)
    assert lake.path("kitchen_scenes", "train-0") == tmp_path / "kitchen_scenes" / "train-0"
    assert lake.path(["a", "b"], "close_door|test-1") == tmp_path / "a" / "b" / "close_door" / "test-1"
    with pytest.raises(InputError):
        lake.path("x", "../escape")
    with pytest.raises(InputError):
        lake.path("bad/asset", None)


def test_env_var_moves_the_lake(tmp_path, monkeypatch):
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(tmp_path / "elsewhere"))
    assert default_root() == (tmp_path / "elsewhere").resolve()
    assert DataLake().root == (tmp_path / "elsewhere").resolve()


def test_writes_are_atomic_and_replace(tmp_path):
    lake = DataLake(tmp_path)
    with lake.writing("asset", "p") as d:
        (d / "x.txt").write_text("one")
        assert not lake.exists("asset", "p")  # invisible until done
    assert (lake.path("asset", "p") / "x.txt").read_text() == "one"
    with pytest.raises(RuntimeError):
        with lake.writing("asset", "p") as d:
            (d / "x.txt").write_text("half")
            raise RuntimeError("boom")
    assert (lake.path("asset", "p") / "x.txt").read_text() == "one"  # old data intact
    assert not any((tmp_path / ".tmp").iterdir())  # temp cleaned
    with lake.writing("asset", "p") as d:
        (d / "y.txt").write_text("two")
    assert sorted(p.name for p in lake.path("asset", "p").iterdir()) == ["y.txt"]  # replaced, not merged
    lake.write_json("asset", "q", "m.json", {"a": 1})
    assert (lake.path("asset", "q") / "m.json").read_text().strip().startswith("{")


def test_atomic_output_dir_leaves_nothing_on_failure(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ValueError):
        with atomic_output_dir(out) as d:
            (d / "f").write_text("x")
            raise ValueError("bad")
    assert list(tmp_path.iterdir()) == []
