"""Another library's policy checkpoint brought into the lake (``Profile.policy_files``): a folder with the file
itself (``model.pth``, a robomimic checkpoint) and a ``policy.json`` (``mobipi-policy/import``: what the file
reads and does, where it came from, its SHA-256), so every stage that reads ``<asset>/<task>/checkpoint`` runs it
as it runs the project's own. The file is checked and loaded once by its library before the folder is written
(temp folder, then rename)."""

from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.policies.checkpoint import IMPORT_FORMAT, load_policy, read_policy_meta


def import_policy(source: str | Path, out_dir: str | Path, task: str) -> dict:
    """Check ``source`` (a robomimic .pth of ``task``), load it once with its library, and write ``out_dir``;
    returns the folder's ``policy.json``."""
    from mobipi_pipeline.io.manifest import file_sha256

    source = Path(source).expanduser().resolve()
    meta = read_policy_meta(source)
    if meta.get("peer") is None:
        raise CheckpointError(f"checkpoint {source} is one of this project's: use it directly, not through "
                              "policy_files")
    if meta["task"] != task:
        raise CheckpointError(f"checkpoint {source} is a {meta['task']!r} policy, not {task!r}")
    policy = load_policy(source, task=task)
    try:
        info = policy.server_info()  # its own library loads it here, not first in a rollout worker
    finally:
        policy.close()
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        shutil.copyfile(source, tmp / "model.pth")
        stored = {**meta, "format": IMPORT_FORMAT, "file": "model.pth", "source": str(source),
                  "source_sha256": file_sha256(source), "library_version": info.get(meta["peer"])}
        (tmp / "policy.json").write_text(json.dumps(stored, indent=2, sort_keys=True) + "\n")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return stored
