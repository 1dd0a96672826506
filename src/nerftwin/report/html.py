"""Small HTML building blocks of the report: escaping, tables, figures, sections and the page.

Every string that may come from a file goes through :func:`esc`; the helpers here take plain
text and return markup, so a caller never concatenates unescaped file content into the page.
"""

from __future__ import annotations

import base64
import hashlib
import html
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
"""Content-Security-Policy of a page without scripts: nothing is fetched, nothing runs; only inline styles and data-URI
images. A page with scripts (the 3D view) adds ``script-src`` with the sha256 of each: exactly those run."""


def script_hash(source: str) -> str:
    """The CSP source expression that lets exactly the inline script ``source`` run: ``'sha256-<base64>'``."""
    digest = hashlib.sha256(source.encode("utf-8")).digest()
    return f"'sha256-{base64.b64encode(digest).decode('ascii')}'"


def page_csp(scripts: Sequence[str]) -> str:
    """The page's Content-Security-Policy: :data:`CSP`, plus ``script-src`` allowing exactly ``scripts``."""
    if not scripts:
        return CSP
    return f"{CSP}; script-src {' '.join(dict.fromkeys(script_hash(s) for s in scripts))}"


CSS = """
:root { --ink: #1d2330; --muted: #5f6b7a; --line: #dde2ea; --panel: #f6f8fb; --accent: #2f6fdf; \
--bad: #b23b3b; --good: #2d7d46; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; \
color: var(--ink); background: #fff; }
header { padding: 20px 32px 14px; border-bottom: 1px solid var(--line); background: var(--panel); }
header h1 { margin: 0 0 4px; font-size: 22px; }
header .sub { color: var(--muted); font-size: 13px; word-break: break-all; }
nav { padding: 8px 32px; border-bottom: 1px solid var(--line); font-size: 13px; display: flex; flex-wrap: wrap; \
row-gap: 4px; }
nav a { color: var(--accent); text-decoration: none; margin-right: 14px; white-space: nowrap; }
main { padding: 4px 32px 40px; max-width: 1280px; }
section { margin: 22px 0 8px; }
section h2 { font-size: 18px; margin: 0 0 8px; padding-bottom: 4px; border-bottom: 2px solid var(--line); }
h3 { font-size: 15px; margin: 14px 0 6px; }
p.note { color: var(--muted); font-style: italic; margin: 6px 0; }
p.caption { color: var(--muted); font-size: 12px; margin: 2px 0 10px; }
.cards { display: flex; flex-wrap: wrap; gap: 10px; margin: 14px 0 4px; }
.card { border: 1px solid var(--line); border-radius: 8px; padding: 8px 14px; min-width: 130px; background: #fff; }
.card .v { font-size: 20px; font-weight: 600; }
.card .k { color: var(--muted); font-size: 12px; }
table { border-collapse: collapse; margin: 6px 0 12px; font-size: 13px; }
th, td { border: 1px solid var(--line); padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: var(--panel); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.dropped td { color: var(--bad); }
p.bad { color: var(--bad); }
.scroll { max-height: 420px; overflow: auto; display: inline-block; max-width: 100%; \
border-bottom: 1px solid var(--line); }
.strip { display: flex; flex-wrap: wrap; gap: 6px; margin: 6px 0 12px; }
.thumb { margin: 0; width: 132px; font-size: 11px; color: var(--muted); }
.thumb img { width: 132px; height: auto; display: block; border: 1px solid var(--line); border-radius: 3px; }
.thumb.dropped img { border: 2px solid var(--bad); }
.thumb.dropped figcaption { color: var(--bad); }
figure.wide { margin: 6px 0 14px; }
figure.wide img { max-width: 100%; height: auto; border: 1px solid var(--line); }
figure.pixel img { image-rendering: pixelated; }
.grid { display: flex; flex-wrap: wrap; gap: 14px; align-items: flex-start; }
.grid figure { margin: 0; text-align: center; font-size: 12px; color: var(--muted); }
.grid figure img { border: 1px solid var(--line); border-radius: 4px; display: block; }
.object { border: 1px solid var(--line); border-radius: 8px; padding: 8px 12px; margin: 0 0 12px; }
.object h3 { margin-top: 4px; }
code { background: var(--panel); padding: 0 3px; border-radius: 3px; }
footer { color: var(--muted); font-size: 12px; padding: 12px 32px; border-top: 1px solid var(--line); }
.scene3d { display: flex; gap: 12px; align-items: flex-start; }
.scene3d-canvas { flex: 1 1 0; min-width: 0; border: 1px solid var(--line); border-radius: 6px; overflow: hidden; }
.scene3d-canvas canvas { display: block; }
.scene3d-layers { flex: 0 0 230px; font-size: 12px; max-height: 560px; overflow-y: auto; }
.scene3d-layers label { display: block; margin: 3px 0; }
.scene3d-layers label small { display: block; color: var(--muted); margin-left: 22px; }
.scene3d-layers button { margin-top: 8px; }
.swatch { display: inline-block; width: 10px; height: 10px; border-radius: 2px; margin: 0 3px 0 2px; \
vertical-align: -1px; }
"""


def esc(value: Any) -> str:
    """Text for HTML (element content and quoted attributes): ``&``, ``<``, ``>``, quotes escaped."""
    return html.escape(str(value), quote=True)


def fmt(value: Any, digits: int = 4) -> str:
    """A short, human string for a JSON value (numbers to ``digits`` significant figures), not yet escaped."""
    if isinstance(value, bool) or value is None:
        return "—" if value is None else str(value).lower()
    if isinstance(value, int):
        return f"{value:,}" if abs(value) >= 10_000 else str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value != 0 and (abs(value) >= 1e6 or abs(value) < 1e-3):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v, digits) for v in value) + "]"
    return str(value)


def is_number(value: Any) -> bool:
    """True for JSON numbers (not booleans)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def table(
    header: Sequence[str], rows: Iterable[Sequence[Any]], row_classes: Sequence[str] | None = None, scroll: bool = False
) -> str:
    """An HTML table; cells are formatted with :func:`fmt` and escaped, numbers right-aligned."""
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = []
    for k, row in enumerate(rows):
        cls = f' class="{esc(row_classes[k])}"' if row_classes and row_classes[k] else ""
        cells = "".join(
            f'<td class="num">{esc(fmt(c))}</td>' if is_number(c) else f"<td>{esc(fmt(c))}</td>" for c in row
        )
        body.append(f"<tr{cls}>{cells}</tr>")
    markup = f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    return f'<div class="scroll">{markup}</div>' if scroll else markup


def img(uri: str, alt: str, width: int | None = None) -> str:
    """An <img> of a data URI (``uri`` must come from :mod:`nerftwin.report.embed`)."""
    if not uri.startswith("data:image/"):
        raise ValueError("the report embeds data-URI images only")
    size = f' width="{int(width)}"' if width else ""
    return f'<img src="{esc(uri)}" alt="{esc(alt)}"{size}>'


def figure(uri: str, caption: str, cls: str = "wide", width: int | None = None) -> str:
    """A captioned image."""
    return f'<figure class="{esc(cls)}">{img(uri, caption, width)}<figcaption>{esc(caption)}</figcaption></figure>'


def note(text: str) -> str:
    """A muted note (why a section or part is empty)."""
    return f'<p class="note">{esc(text)}</p>'


def caption(text: str) -> str:
    """A small caption line under a figure or table."""
    return f'<p class="caption">{esc(text)}</p>'


def cards(items: Sequence[tuple[str, Any]]) -> str:
    """A row of headline figures: (label, value)."""
    inner = "".join(
        f'<div class="card"><div class="v">{esc(fmt(v, 3) if is_number(v) else v)}</div>'
        f'<div class="k">{esc(k)}</div></div>'
        for k, v in items
    )
    return f'<div class="cards">{inner}</div>'


@dataclass
class Section:
    """One section of the report.

    Attributes:
        key: anchor id (letters, digits, dashes).
        title: heading text.
        body: markup (built with these helpers).
        present: False when the inputs were missing; ``body`` then holds the note saying so.
        scripts: inline scripts the section needs, run in order at the end of the page (the page's policy lets
            exactly these run); scripts that several sections share run once.
    """

    key: str
    title: str
    body: str
    present: bool = True
    scripts: tuple[str, ...] = ()


@dataclass
class Page:
    """The whole report: a title, a subtitle, headline cards and the sections."""

    title: str
    subtitle: str
    sections: list[Section] = field(default_factory=list)
    headline: list[tuple[str, Any]] = field(default_factory=list)
    footer: str = ""

    def render(self) -> str:
        """The complete, self-contained HTML document (no external resource; only the sections' own scripts)."""
        links = "".join(f'<a href="#{esc(s.key)}">{esc(s.title)}</a>' for s in self.sections)
        scripts = list(dict.fromkeys(script for s in self.sections for script in s.scripts))
        if any("</script" in script.lower() for script in scripts):
            raise ValueError("an inline script may not contain '</script'")
        body = "".join(
            f'<section id="{esc(s.key)}" data-present="{str(s.present).lower()}">'
            f"<h2>{esc(s.title)}</h2>{s.body}</section>"
            for s in self.sections
        )
        return (
            '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{page_csp(scripts)}">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body>"
            f'<header><h1>{esc(self.title)}</h1><div class="sub">{esc(self.subtitle)}</div>'
            f"{cards(self.headline) if self.headline else ''}</header>"
            f"<nav>{links}</nav><main>{body}</main><footer>{esc(self.footer)}</footer>"
            + "".join(f"<script>{script}</script>" for script in scripts)
            + "</body></html>\n"
        )
