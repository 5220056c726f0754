"""Helpers for asset metadata (embedded images)."""

from __future__ import annotations

import base64

import dagster as dg


def md_images(images: dict[str, bytes], width: int = 160) -> dg.MetadataValue:
    """A markdown metadata value showing PNG images inline, captioned by their keys."""
    cells = []
    for name, png in images.items():
        b64 = base64.b64encode(png).decode()
        cells.append(f"**{name}**<br/><img src=\"data:image/png;base64,{b64}\" width=\"{width}\"/>")
    return dg.MetadataValue.md("\n\n".join(cells))
