"""A lock of what each asset module's code versions were recorded against, so that a change to the library
code an asset runs cannot slip past its ``code_version`` unnoticed.

Dagster (and ``mobipi run``'s reuse) treat an asset as up to date while its ``code_version`` string and its
upstream data are unchanged. A fix in a library module (say K_col's arm band in ``sim/footprint.py``) changes
the asset's output but not that string, so a lake built before the fix keeps its stale results.

For every module in ``mobipi_pipeline/assets/`` this records its code-version expressions and a fingerprint of
every ``mobipi_pipeline`` module it imports, directly or through other modules. A fingerprint is the module's
token stream without comments, docstrings or layout, so rewording a docstring or re-wrapping lines does not
count as a change. Fingerprints hold for one Python minor version (3.12 splits f-strings into several tokens);
the project pins 3.11.

    python -m mobipi_pipeline.code_versions            # lists what changed since the lock (exit 1 if anything)
    python -m mobipi_pipeline.code_versions --update   # rewrites the lock, after bumping what needed a bump

``tests/test_code_versions.py`` fails while the lock is out of date and names the assets and modules.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import io
import json
import sys
import tokenize
from pathlib import Path

PACKAGE = "mobipi_pipeline"
ROOT = Path(__file__).resolve().parent
LOCK = ROOT / "assets" / "code_versions.lock.json"
_SKIP_TOKENS = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                tokenize.ENCODING, tokenize.ENDMARKER}


def module_path(name: str) -> Path | None:
    """The source file of package module ``name`` (``mobipi_pipeline.x.y``), or None if there is none."""
    rel = Path(*name.split(".")[1:])
    for p in (ROOT / rel.with_suffix(".py"), ROOT / rel / "__init__.py"):
        if p.is_file():
            return p
    return None


def _docstring_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            value = first.value if isinstance(first, ast.Expr) else None
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                lines.update(range(first.lineno, first.end_lineno + 1))
    return lines


def fingerprint(path: Path) -> str:
    """sha256 (16 hex digits) of the file's tokens, comments, docstrings and layout left out."""
    src = path.read_text()
    skip = _docstring_lines(ast.parse(src, str(path)))
    toks = [t.string for t in tokenize.generate_tokens(io.StringIO(src).readline)
            if t.type not in _SKIP_TOKENS and t.start[0] not in skip]
    return hashlib.sha256("\x1f".join(toks).encode()).hexdigest()[:16]


def _imports(path: Path, name: str) -> set[str]:
    """Package modules that module ``name`` imports anywhere (function-local imports too)."""
    out: set[str] = set()
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == PACKAGE)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            if base.split(".")[0] != PACKAGE:
                continue
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names if module_path(f"{base}.{a.name}") is not None)
    return {m for m in out if module_path(m) is not None}


def closure(asset_module: str) -> list[str]:
    """``asset_module`` and the package modules it reaches through imports. Other asset modules count too:
    some hold shared steps (``mimicgen_demos.materialize_demos`` serves the mobile demos as well)."""
    seen, todo = set(), [asset_module]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(module_path(m), m))
    return sorted(seen)


def code_version_expressions(path: Path) -> list[str]:
    """The source text of every ``code_version=`` argument in the module, in order."""
    src = path.read_text()
    return [ast.get_source_segment(src, kw.value) for node in ast.walk(ast.parse(src, str(path)))
            if isinstance(node, ast.Call) for kw in node.keywords if kw.arg == "code_version"]


def current() -> dict:
    """{asset module: {"code_versions": [...], "sources": {module: fingerprint}}} for this checkout."""
    out = {}
    for p in sorted((ROOT / "assets").glob("*.py")):
        versions = code_version_expressions(p)
        if not versions:
            continue
        name = f"{PACKAGE}.assets.{p.stem}"
        out[name] = {"code_versions": versions, "sources": {m: fingerprint(module_path(m)) for m in closure(name)}}
    return out


def stale(lock: dict, now: dict) -> list[str]:
    """One line per asset module whose sources changed while its code versions did not (or that is new)."""
    lines = []
    for name, entry in now.items():
        old = lock.get(name)
        if old is None:
            lines.append(f"{name}: not in the lock")
            continue
        changed = sorted(m for m, h in entry["sources"].items() if old["sources"].get(m) != h)
        gone = sorted(set(old["sources"]) - set(entry["sources"]))
        if not changed and not gone:
            continue
        what = ", ".join(changed + [f"{m} (no longer imported)" for m in gone])
        bumped = entry["code_versions"] != old["code_versions"]
        lines.append(f"{name}: {what} changed since the lock; code versions "
                     + ("bumped to " + ", ".join(entry["code_versions"]) if bumped
                        else "unchanged (" + ", ".join(entry["code_versions"]) + ")"))
    lines += [f"{name}: in the lock but no longer an asset module" for name in lock if name not in now]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="rewrite the lock from this checkout")
    a = ap.parse_args(argv)
    now = current()
    if a.update:
        from mobipi_pipeline.io.data_lake import atomic_write_bytes

        atomic_write_bytes(LOCK, (json.dumps(now, indent=1, sort_keys=True) + "\n").encode())
        print(f"wrote {LOCK} ({len(now)} asset modules)")
        return 0
    lock = json.loads(LOCK.read_text()) if LOCK.is_file() else {}
    lines = stale(lock, now)
    for line in lines:
        print(line)
    if lines:
        print("\nFor each asset above: if its output changes with that code, bump its code_version; then run "
              "`python -m mobipi_pipeline.code_versions --update`.")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
