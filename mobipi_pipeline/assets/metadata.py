"""Helpers for asset metadata (embedded images, column schemas) and the assets' catalogue entries (owner, kinds)."""

from __future__ import annotations

import base64
import io

import dagster as dg


def md_images(images: dict[str, bytes], width: int = 160) -> dg.MetadataValue:
    """A markdown metadata value showing PNG images inline, captioned by their keys.

    Markdown image syntax with a data URI: the Dagster UI renders it (it drops raw ``<img>`` HTML and shows
    only the caption). Images wider than ``2 * width`` px are scaled down to that width first, so the
    metadata stays small; the UI fits them to its column."""
    from PIL import Image

    cells = []
    for name, png in images.items():
        with Image.open(io.BytesIO(png)) as im:
            if im.width > 2 * width:
                im = im.convert("RGBA" if "A" in im.getbands() else "RGB").resize((2 * width, max(1, round(im.height * 2 * width / im.width))), Image.LANCZOS)
                buf = io.BytesIO()
                im.save(buf, format="PNG")
                png = buf.getvalue()
        b64 = base64.b64encode(png).decode()
        cells.append(f"**{name}**\n\n![{name}](data:image/png;base64,{b64})")
    return dg.MetadataValue.md("\n\n".join(cells))


OWNER = "team:mobipi"


def catalogue(*kinds: str) -> dict:
    """``@dg.asset`` arguments the UI shows as the asset's owner and kind icons (Dagster allows three kinds)."""
    assert 0 < len(kinds) <= 3, kinds
    return {"owners": [OWNER], "kinds": set(kinds)}


_TYPES = {"b": "bool", "i": "int", "u": "int", "f": "float", "O": "string", "U": "string", "M": "datetime"}


def column_schema(frame) -> dg.TableSchema:
    """A DataFrame's columns and their types, as Dagster's ``dagster/column_schema`` metadata shows them."""
    return dg.TableSchema(columns=[dg.TableColumn(str(name), _TYPES.get(dtype.kind, str(dtype)))
                                   for name, dtype in frame.dtypes.items()])


def parquet_column_schema(path) -> dg.TableSchema:
    """The columns of a parquet file and their types (its footer only: no rows read)."""
    import pyarrow.parquet as pq

    return dg.TableSchema(columns=[dg.TableColumn(f.name, str(f.type)) for f in pq.read_schema(path)])
