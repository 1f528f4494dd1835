"""Self-contained HTML rendering of report blocks: inline CSS, PNGs as base64 data URIs, no scripts."""

from __future__ import annotations

import base64
from html import escape
from pathlib import Path
from typing import Sequence

from graspeval.files import atomic_write_text
from graspeval.report.markdown import Block, Bullets, Callout, Figure, Gallery, Heading, Paragraph, Table

__all__ = ["render_html", "write_html"]

_CSS = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; color: #1d2327;
       max-width: 1100px; margin: 24px auto; padding: 0 20px; background: #fff; }
h1 { font-size: 26px; margin-bottom: 4px; } h2 { font-size: 20px; margin-top: 32px;
     border-bottom: 1px solid #d0d7de; padding-bottom: 4px; }
table { border-collapse: collapse; margin: 10px 0 6px; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #d0d7de; padding: 4px 10px; text-align: right; }
th { background: #f3f5f7; } td:first-child, th:first-child { text-align: left; }
td.text { text-align: left; max-width: 620px; overflow-wrap: anywhere; }
p.note { color: #57606a; font-size: 13px; } caption { caption-side: bottom; color: #57606a;
     font-size: 13px; text-align: left; padding-top: 4px; }
figure { margin: 10px 0; display: inline-block; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #e5e8eb; }
figcaption { font-size: 13px; color: #3d444b; max-width: 520px; }
.gallery { display: flex; flex-wrap: wrap; gap: 14px; }
.gallery figure { width: 520px; }
.callout { border: 2px solid #bf8700; border-left-width: 8px; background: #fff8e5; padding: 10px 14px;
           margin: 14px 0; } .callout strong { color: #7d4e00; }
"""


def _is_number(text: str) -> bool:
    try:
        float(text.replace("+", "", 1).replace("%", ""))
    except ValueError:
        return text in ("-", "")
    return True


def _table(t: Table) -> str:
    attr = f' id="{escape(t.table_id)}"' if t.table_id else ""
    head = "".join(f"<th>{escape(h)}</th>" for h in t.header)
    body = []
    for row in t.rows:
        cells = []
        for i, c in enumerate(row):
            cls = "" if i == 0 or _is_number(str(c)) else ' class="text"'
            cells.append(f"<td{cls}>{escape(str(c))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    caption = f"<caption>{escape(t.caption)}</caption>" if t.caption else ""
    return f"<table{attr}>{caption}<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _figure(f: Figure) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    cap = f"<figcaption>{escape(f.caption)}</figcaption>" if f.caption else ""
    return (f'<figure id="fig-{escape(f.name)}"><img alt="{escape(f.alt)}" '
            f'src="data:image/png;base64,{data}">{cap}</figure>')


def _block(b: Block) -> str:
    if isinstance(b, Heading):
        return f"<h{b.level}>{escape(b.text)}</h{b.level}>"
    if isinstance(b, Paragraph):
        return f'<p class="note">{escape(b.text)}</p>' if b.note else f"<p>{escape(b.text)}</p>"
    if isinstance(b, Callout):
        return f'<div class="callout" role="note"><strong>{escape(b.title)}</strong> {escape(b.text)}</div>'
    if isinstance(b, Bullets):
        return "<ul>" + "".join(f"<li>{escape(i)}</li>" for i in b.items) + "</ul>"
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Figure):
        return _figure(b)
    if isinstance(b, Gallery):
        return '<div class="gallery">' + "".join(_figure(f) for f in b.figures) + "</div>"
    raise ValueError(f"block: expected one of Heading, Paragraph, Callout, Bullets, Table, Figure, Gallery, "
                     f"got {type(b).__name__}")


def render_html(blocks: Sequence[Block], title: str) -> str:
    """One HTML page holding everything it shows (opens from disk, no server, no network)."""
    body = "\n".join(_block(b) for b in blocks)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{escape(title)}</title><style>{_CSS}</style></head>\n<body>\n{body}\n</body></html>\n")


def write_html(blocks: Sequence[Block], path: str | Path, title: str) -> Path:
    """Write the page atomically; returns ``path``."""
    path = Path(path)
    atomic_write_text(path, render_html(blocks, title))
    return path
