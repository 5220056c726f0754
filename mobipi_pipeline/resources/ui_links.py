"""The ``mlflow_run`` and ``report_page`` links on the assets' pages follow the MLflow UI the user runs.

A materialisation records its MLflow links with the address of the moment (``$MOBIPI_MLFLOW_UI``, default
http://127.0.0.1:5000); Dagster keeps that metadata as written. :func:`relink_mlflow` rewrites the address part
of every MLflow link (the entries named in ``LINK_KEYS``) in the instance's stored materialisations (the event log, and the copy Dagster keeps
of each asset's latest one) to the address given, leaving the path (experiment, run, tab) as it was. ``mobipi
run``, ``mobipi materialize`` and ``mobipi home`` call it, and so does the code location when ``dagster dev``
loads it: a UI started with another ``MOBIPI_MLFLOW_UI`` opens its links there.

A marker in the Dagster home (the address last applied and the last event scanned) keeps a repeat call to the
events stored since. The rewrite is textual on Dagster's serialised events: only the address before
``/#/experiments/`` in those entries' URLs changes, so everything else stays byte for byte as Dagster wrote it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

MARKER = ".mobipi-mlflow-links.json"
LINK_KEYS = ("mlflow_run", "report_page")  # the metadata entries that hold MLflow UI links
# one such entry as Dagster serialises it: its URL (address, then the page's path), then its key
_LINK = re.compile(r'("__class__": "UrlMetadataEntryData", "url": ")https?://[^"/]+(/#/experiments/[^"]*"\}, '
                   r'"label": "(?:' + "|".join(LINK_KEYS) + r')")')
_SHAPE = "%/#/experiments/%"


def _retarget(text: str, origin: str) -> str:
    return _LINK.sub(lambda m: f"{m.group(1)}{origin}{m.group(2)}", text)


def relink_mlflow(instance, ui_base: str, home: str | Path | None = None) -> int:
    """Point the instance's stored MLflow links at ``ui_base``; returns how many events were rewritten."""
    import sqlalchemy as db
    from dagster._core.storage.event_log.schema import AssetKeyTable, SqlEventLogStorageTable
    from dagster._core.storage.event_log.sql_event_log import SqlEventLogStorage

    from mobipi_pipeline.resources.store_init import file_lock

    storage = instance.event_log_storage
    if not isinstance(storage, SqlEventLogStorage):  # (an in-memory instance: nothing kept)
        return 0
    origin = ui_base.rstrip("/")
    folder = Path(home or instance.root_directory)
    marker = folder / MARKER
    events = SqlEventLogStorageTable
    with file_lock(folder / ".mobipi-links.lock"):
        try:
            seen = json.loads(marker.read_text())
        except (OSError, ValueError):
            seen = {}
        since = int(seen.get("last_id", 0)) if seen.get("origin") == origin else 0
        query = (db.select(events.c.id, events.c.run_id, events.c.event)
                 .where(events.c.dagster_event_type == "ASSET_MATERIALIZATION")
                 .where(events.c.id > since).order_by(events.c.id))
        with storage.index_connection() as conn:
            last = conn.execute(db.select(db.func.max(events.c.id))).scalar() or 0
            rows = conn.execute(query.where(events.c.event.like(_SHAPE))).fetchall()
        changed = [(row.id, row.run_id, row.event, new) for row in rows
                   if (new := _retarget(row.event, origin)) != row.event]
        if changed:
            with storage.index_transaction() as conn:
                for storage_id, _, _, new in changed:
                    conn.execute(events.update().where(events.c.id == storage_id).values(event=new))
                # each asset's latest materialisation, kept whole in its asset_keys row
                latest = conn.execute(db.select(AssetKeyTable.c.asset_key, AssetKeyTable.c.last_materialization)
                                      .where(AssetKeyTable.c.last_materialization.like(_SHAPE))).fetchall()
                for key, text in latest:
                    if (new := _retarget(text, origin)) != text:
                        conn.execute(AssetKeyTable.update().where(AssetKeyTable.c.asset_key == key)
                                     .values(last_materialization=new))
            for _, run_id, old, new in changed:  # the run's own copy (sqlite keeps one per run; elsewhere no-op)
                with storage.run_connection(run_id) as conn:
                    conn.execute(events.update().where(events.c.run_id == run_id).where(events.c.event == old)
                                 .values(event=new))
        tmp = marker.with_name(marker.name + ".tmp")
        tmp.write_text(json.dumps({"origin": origin, "last_id": int(last)}))
        tmp.replace(marker)
    return len(changed)
