"""Helpers for asset metadata (embedded images)."""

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
