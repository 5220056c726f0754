"""The benchmark report as one self-contained HTML page: the report's markdown (headings, paragraphs, tables)
turned into HTML, and the bar chart and the per-scene maps of reached poses inlined as PNG data URIs, so the
page opens from its path in any browser, without Dagster, MLflow or network access."""

from __future__ import annotations

import base64
import html
import re

_STYLE = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:13px}th,td{border:1px solid #ccc;padding:4px 8px;
text-align:left;vertical-align:top}th{background:#f3f3f3}figure{margin:1.5em 0}figcaption{font-size:13px;
color:#555}img{max-width:100%;height:auto}code{background:#f3f3f3;padding:0 3px}"""


def _inline(text: str) -> str:
    """Escape ``text`` and turn its `code` spans into <code>, its **bold** into <strong>."""
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text, quote=False))
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_to_html(md: str) -> str:
    """The subset of markdown the report writes: ``#`` headings, paragraphs, ``- `` lists and pipe tables."""
    out, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")), 6)
            out.append(f"<h{level}>{_inline(line.lstrip('#').strip())}</h{level}>")
            i += 1
        elif line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(lines[i])
                i += 1
            body = [r for r in rows[1:] if not re.fullmatch(r"\s*\|?[\s:|-]+\|?\s*", r)]
            head = "".join(f"<th>{_inline(c)}</th>" for c in _cells(rows[0]))
            trs = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in _cells(r)) + "</tr>" for r in body)
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:].strip())}</li>")
                i += 1
            out.append(f"<ul>{''.join(items)}</ul>")
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].startswith(("#", "|", "- ")):
                para.append(lines[i].strip())
                i += 1
            out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


def figure(png: bytes, caption: str) -> str:
    src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    alt = html.escape(caption)
    return f'<figure><img src="{src}" alt="{alt}"><figcaption>{alt}</figcaption></figure>'


def report_page(md: str, bar_chart: bytes, maps: dict[str, bytes], title: str) -> str:
    """The whole page: the report's text and tables, the bar chart, then one map per (task, scene) caption."""
    parts = [markdown_to_html(md), "<h2>Success by task and method</h2>",
             figure(bar_chart, "success rate per task and method, Wilson 95 % intervals")]
    if maps:
        parts.append("<h2>Reached poses per scene</h2>")
        parts += [figure(png, caption) for caption, png in maps.items()]
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{_STYLE}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>\n")
