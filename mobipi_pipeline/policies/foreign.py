"""Another library's policy checkpoint brought into the lake (``Profile.policy_files``): a folder with the file
itself (``model.pth``, a robomimic checkpoint; ``model/``, a LeRobot pretrained_model folder) and a ``policy.json`` (``mobipi-policy/import``: what the file
reads and does, where it came from, its SHA-256), so every stage that reads ``<asset>/<task>/checkpoint`` runs it
as it runs the project's own. The file is checked and loaded once by its library before the folder is written
(temp folder, then rename)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.policies.checkpoint import IMPORT_FORMAT, check_task, load_policy, read_policy_meta


def import_policy(source: str | Path, out_dir: str | Path, task: str) -> dict:
    """Check ``source`` (a robomimic .pth or a LeRobot folder of ``task``), load it once with its library, and
    write ``out_dir`` (a temp folder, then renamed); returns the folder's ``policy.json``."""
    from mobipi_pipeline.io.data_lake import atomic_output_dir
    from mobipi_pipeline.io.manifest import file_sha256, tree_sha256

    source = Path(source).expanduser().resolve()
    meta = read_policy_meta(source)
    if meta.get("peer") is None:
        raise CheckpointError(f"checkpoint {source} is one of this project's: use it directly, not through "
                              "policy_files")
    check_task(source, meta, task)
    meta["task"] = task
    policy = load_policy(source, task=task)
    try:
        info = policy.server_info()  # its own library loads it here, not first in a rollout worker
    finally:
        policy.close()
    src = Path(meta["file"])  # (a LeRobot checkpoint folder: its pretrained_model)
    with atomic_output_dir(out_dir) as tmp:
        if src.is_dir():
            name = "model"
            shutil.copytree(src, tmp / name)
            digest = tree_sha256(src)
        else:
            name = "model.pth"
            shutil.copyfile(src, tmp / name)
            digest = file_sha256(src)
        stored = {**meta, "format": IMPORT_FORMAT, "file": name, "source": str(src), "source_sha256": digest,
                  "library_version": info.get(meta["peer"])}
        (tmp / "policy.json").write_text(json.dumps(stored, indent=2, sort_keys=True) + "\n")
    return stored
