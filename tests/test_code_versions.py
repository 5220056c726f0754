"""The code-version lock: a library change an asset runs must come with a deliberate decision about that
asset's ``code_version`` (see ``mobipi_pipeline/code_versions.py``)."""

import json
import textwrap

from mobipi_pipeline import code_versions as cv


def test_lock_is_current():
    lock = json.loads(cv.LOCK.read_text())
    lines = cv.stale(lock, cv.current())
    assert not lines, ("library code changed under these assets since their code versions were recorded:\n  "
                       + "\n  ".join(lines) + "\nIf an asset's output changes with that code, bump its code_version; "
                       "then run `python -m mobipi_pipeline.code_versions --update`.")


def test_fingerprint_ignores_comments_docstrings_and_layout_but_not_code(tmp_path):
    base = '''
        """Module docstring."""
        def f(x):
            """Doc."""
            return x + 1  # a comment
    '''
    variants = {
        "same": '''
            """Reworded module docstring,
            over two lines."""
            def f(x):
                """Other doc."""

                # a new comment
                return x+1
        ''',
        "code": '''
            """Module docstring."""
            def f(x):
                """Doc."""
                return x + 2  # a comment
        ''',
    }
    paths = {}
    for name, src in {"base": base, **variants}.items():
        paths[name] = tmp_path / f"{name}.py"
        paths[name].write_text(textwrap.dedent(src))
    assert cv.fingerprint(paths["same"]) == cv.fingerprint(paths["base"])
    assert cv.fingerprint(paths["code"]) != cv.fingerprint(paths["base"])


def test_closure_reaches_the_library_code_behind_an_asset():
    # session 11 changed K_col's arm band in sim/footprint.py; occupancy_maps (scene_models) runs it through
    # scans/occupancy.py without importing it directly
    assert "mobipi_pipeline.sim.footprint" in cv.closure("mobipi_pipeline.assets.scene_models")
    # the mobile demos run mimicgen_demos' shared step, which runs the demo generator
    assert "mobipi_pipeline.demos.mimicgen" in cv.closure("mobipi_pipeline.assets.nav_demos")


def test_stale_names_the_changed_module_and_whether_the_version_moved():
    now = {"mobipi_pipeline.assets.a": {"code_versions": ['"a-v1"'], "sources": {"m.x": "1", "m.y": "2"}}}
    assert cv.stale(now, now) == []
    changed = {"mobipi_pipeline.assets.a": {"code_versions": ['"a-v1"'], "sources": {"m.x": "1", "m.y": "3"}}}
    (line,) = cv.stale(now, changed)
    assert "m.y" in line and "m.x" not in line and "unchanged" in line
    bumped = {"mobipi_pipeline.assets.a": {"code_versions": ['"a-v2"'], "sources": {"m.x": "1", "m.y": "3"}}}
    (line,) = cv.stale(now, bumped)
    assert "bumped to \"a-v2\"" in line
    assert cv.stale({}, now) == ["mobipi_pipeline.assets.a: not in the lock"]
