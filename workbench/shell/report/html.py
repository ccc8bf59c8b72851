"""HTML rendering: one self-contained file (inline SVG figures, inline CSS, no network)."""

from __future__ import annotations

import re

import jinja2
from markupsafe import Markup

from workbench.shell.report.content import (VERDICT_COLOURS, Document, Equation, Figure,
                                            Paragraph, Table, verdict_category)

__all__ = ["render_html"]

_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{{ doc.title }}</title>
<style>
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; max-width: 62rem; \
margin: 2rem auto;
       padding: 0 1rem; color: #222; line-height: 1.45; }
h1 { font-size: 1.7rem; margin-bottom: .2rem; } \
h2 { border-bottom: 1px solid #ccc; margin-top: 2.2rem; }
.subtitle { color: #555; margin-top: 0; }
.tablewrap { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .85rem; }
th, td { border: 1px solid #bbb; padding: .25rem .5rem; text-align: left; vertical-align: top;
         overflow-wrap: normal; word-break: normal; hyphens: manual; }
tr.note td { border-top: none; font-size: .8rem; font-style: italic; color: #444;
            white-space: pre-line;
            background: #fafafa; }
td.verdict { font-weight: bold; white-space: nowrap; }
th { background: #f0f0f0; } \
caption { caption-side: bottom; font-size: .85rem; color: #555; text-align: left; }
.eq { font-family: "DejaVu Sans Mono", monospace; background: #f7f7f7; padding: .4rem .7rem;
      white-space: pre-wrap; }
figure { margin: 1rem 0; } figure svg { max-width: 100%; height: auto; }
figcaption { font-size: .85rem; color: #555; }
</style></head><body>
<h1>{{ doc.title }}</h1><p class="subtitle">{{ doc.subtitle }}</p>
<nav><ol>{% for s in doc.sections %}\
<li><a href="#s{{ loop.index }}">{{ s.title }}</a></li>{% endfor %}</ol></nav>
{% for s in doc.sections %}<section id="s{{ loop.index }}"><h2>{{ loop.index }}. {{ s.title }}</h2>
{% for b in s.blocks %}{% if b.kind == "p" %}<p>{{ b.text }}</p>
{% elif b.kind == "eq" %}<div class="eq">{{ b.text }}</div>
{% elif b.kind == "table" %}<div class="tablewrap"><table>\
{% if b.caption %}<caption>{{ b.caption }}</caption>{% endif %}
<thead><tr>{% for h in b.head %}<th>{{ h }}</th>{% endfor %}</tr></thead><tbody>
{% for r in b.rows %}<tr>{% for c in r %}{% if loop.index0 == b.verdict_col %}\
<td class="verdict" style="{{ verdict_style(c) }}">{{ c }}</td>\
{% else %}<td>{{ c }}</td>{% endif %}{% endfor %}</tr>
{% if b.notes and b.notes[loop.index0] %}<tr class="note"><td colspan="{{ b.head|length }}">\
{{ b.notes[loop.index0] }}</td></tr>{% endif %}{% endfor %}\
</tbody></table></div>
{% elif b.kind == "fig" %}<figure>{{ b.svg }}<figcaption>{{ b.caption }}</figcaption></figure>
{% endif %}{% endfor %}</section>
{% endfor %}</body></html>
"""


def _strip_xml_header(svg: bytes) -> str:
    text = svg.decode("utf-8")
    text = re.sub(r"^<\?xml[^>]*>\s*", "", text)
    text = re.sub(r"<!DOCTYPE[^>]*>\s*", "", text)
    return text


def _rgb(c: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*c)


def verdict_style(text: str) -> str:
    """Inline CSS of a verdict cell: the same colours as the PDF's (VERDICT_COLOURS)."""
    fg, bg = VERDICT_COLOURS[verdict_category(str(text))]
    return f"color: {_rgb(fg)}; background: {_rgb(bg)};"


def render_html(doc: Document) -> bytes:
    """Render the document as one self-contained UTF-8 HTML page."""
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    blocks = []
    for s in doc.sections:
        bl = []
        for b in s.blocks:
            if isinstance(b, Paragraph):
                bl.append({"kind": "p", "text": b.text})
            elif isinstance(b, Equation):
                bl.append({"kind": "eq", "text": b.text})
            elif isinstance(b, Table):
                bl.append({"kind": "table", "head": b.head, "rows": b.rows, "caption": b.caption,
                           "notes": b.notes, "verdict_col": b.verdict_col})
            elif isinstance(b, Figure):
                bl.append({"kind": "fig", "svg": Markup(_strip_xml_header(b.svg)),
                           "caption": b.caption})
            else:  # pragma: no cover - programming error
                raise TypeError(f"unknown block {type(b).__name__}")
        blocks.append({"title": s.title, "blocks": bl})
    env.globals["verdict_style"] = verdict_style
    html = env.from_string(_TEMPLATE).render(
        doc={"title": doc.title, "subtitle": doc.subtitle, "sections": blocks})
    return html.encode("utf-8")
