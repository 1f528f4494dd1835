"""Report documents as a list of blocks (headings, text, tables, figures) and their Markdown rendering."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence, Union

from graspeval.files import atomic_write_text

__all__ = [
    "Block",
    "Bullets",
    "Callout",
    "Figure",
    "Gallery",
    "Heading",
    "Paragraph",
    "Table",
    "fmt_value",
    "render_markdown",
    "write_markdown",
]


@dataclass(frozen=True)
class Heading:
    """A section title; level 1 is the document's title."""

    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    """Plain text; ``note`` paragraphs are shown smaller (footnotes, reasons)."""

    text: str
    note: bool = False


@dataclass(frozen=True)
class Callout:
    """A boxed warning the reader must not miss (e.g. a screening mode): a bold title, then text."""

    title: str
    text: str


@dataclass(frozen=True)
class Bullets:
    """A list of plain-text items."""

    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table of strings. ``table_id`` names it in HTML (``id`` attribute) for readers and tests."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    table_id: str = ""
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """A PNG image. ``name``: file stem in the Markdown report's image folder (unique per document)."""

    png: bytes = field(repr=False)
    name: str
    alt: str
    caption: str = ""


@dataclass(frozen=True)
class Gallery:
    """Figures shown side by side where the page is wide enough."""

    figures: tuple[Figure, ...]


Block = Union[Heading, Paragraph, Callout, Bullets, Table, Figure, Gallery]


def fmt_value(value: float | None, fmt: str = ".2f", missing: str = "-") -> str:
    """A number for a table, or ``missing`` for None."""
    return missing if value is None else format(float(value), fmt)


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_table(t: Table) -> list[str]:
    lines = ["| " + " | ".join(_md_cell(h) for h in t.header) + " |",
             "|" + "|".join("---" for _ in t.header) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in t.rows]
    if t.caption:
        lines += ["", f"*{t.caption}*"]
    return lines


def _md_figure(f: Figure, image_dir: str | None) -> list[str]:
    target = f"{image_dir}/{f.name}.png" if image_dir else f"{f.name}.png"
    lines = [f"![{f.alt}]({target})"]
    return lines + ([f"*{f.caption}*"] if f.caption else [])


def render_markdown(blocks: Sequence[Block], image_dir: str | None = None) -> str:
    """The blocks as Markdown; figures link to ``<image_dir>/<name>.png`` (written by ``write_markdown``)."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + b.text]
        elif isinstance(b, Paragraph):
            out += [f"*{b.text}*" if b.note else b.text]
        elif isinstance(b, Callout):
            out += [f"> **{b.title}** {b.text}"]
        elif isinstance(b, Bullets):
            out += [f"- {item}" for item in b.items]
        elif isinstance(b, Table):
            out += _md_table(b)
        elif isinstance(b, Figure):
            out += _md_figure(b, image_dir)
        elif isinstance(b, Gallery):
            for f in b.figures:
                out += _md_figure(f, image_dir) + [""]
            out = out[:-1]
        else:
            raise ValueError(f"block: expected one of Heading, Paragraph, Callout, Bullets, Table, Figure, Gallery, "
                             f"got {type(b).__name__}")
        out.append("")
    return "\n".join(out).rstrip("\n") + "\n"


def _figures(blocks: Sequence[Block]) -> list[Figure]:
    figs: list[Figure] = []
    for b in blocks:
        figs += [b] if isinstance(b, Figure) else list(b.figures) if isinstance(b, Gallery) else []
    return figs


def write_markdown(blocks: Sequence[Block], path: str | Path) -> Path:
    """Write ``path`` (e.g. report.md) and its PNGs into ``<stem>_files/`` beside it; returns ``path``.

    Stale PNGs from an earlier report in that folder are removed, so the folder matches the text.
    """
    path = Path(path)
    image_dir = path.with_name(f"{path.stem}_files")
    figs = _figures(blocks)
    names = [f.name for f in figs]
    if len(set(names)) != len(names):
        raise ValueError(f"figure names: expected unique names, got {names}")
    image_dir.mkdir(parents=True, exist_ok=True)
    for old in image_dir.glob("*.png"):
        if old.stem not in names:
            old.unlink()
    for f in figs:
        (image_dir / f"{f.name}.png").write_bytes(f.png)
    atomic_write_text(path, render_markdown(blocks, image_dir.name))
    return path
