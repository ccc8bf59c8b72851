"""PDF rendering with fpdf2 (pip only): selectable text, tables as text, vector (SVG) figures
with their text as text.

Text uses the DejaVu fonts that ship with Matplotlib, so Greek letters and
mathematical symbols render without any system library.  The creation date is
fixed so that the same content gives the same bytes.  Every table is laid out to the
page width with no word broken inside (:func:`table_layout`); a table that cannot fit
at the smallest font is reported by :func:`table_problems`.
"""

from __future__ import annotations

import datetime
import io
import logging
from pathlib import Path

import matplotlib
from fpdf import FPDF
from fpdf.fonts import FontFace

from workbench.shell.report.content import (VERDICT_COLOURS, Document, Equation, Figure,
                                            Paragraph, Table, verdict_category)

__all__ = ["render_pdf", "table_layout", "table_problems"]

_FONT_DIR = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
#: Text font family: Matplotlib's DejaVu Sans, under the name its SVG text uses.
_SANS = "DejaVu Sans"
_EPOCH = datetime.datetime(2000, 1, 1, tzinfo=datetime.timezone.utc)
#: Table font sizes tried, largest first (pt).
TABLE_SIZES = (8.5, 8.0, 7.5, 7.0, 6.5, 6.0)
#: Cell padding (mm) on each side, and the allowance for the rule and rounding.
_PAD = 1.0
_SLACK = 0.8


class _PDF(FPDF):
    def footer(self):
        self.set_y(-12)
        self.set_font(_SANS, size=8)
        self.cell(0, 8, f"{self.page_no()}", align="C")


def _new_pdf(title: str = "") -> _PDF:
    pdf = _PDF(format="A4")
    pdf.set_creation_date(_EPOCH)
    pdf.set_title(title)
    # one family for the text and the figures' <text> elements (Matplotlib names it so)
    for style, f in (("", "DejaVuSans.ttf"), ("B", "DejaVuSans-Bold.ttf"),
                     ("I", "DejaVuSans-Oblique.ttf"), ("BI", "DejaVuSans-BoldOblique.ttf")):
        pdf.add_font(_SANS, style, str(_FONT_DIR / f))
    pdf.add_font("dvm", "", str(_FONT_DIR / "DejaVuSansMono.ttf"))
    return pdf


def _widths_at(pdf: FPDF, table: Table, size: float) -> tuple[list[float], list[float]]:
    """(narrowest, natural) width of every column at ``size``: the longest word of any cell
    (bold in the head) and the longest whole cell, padding included (mm)."""
    n = len(table.head)
    lo, nat = [0.0] * n, [0.0] * n
    for head, cells in [(True, [table.head]), (False, table.rows)]:
        for r in cells:
            for j, c in enumerate(r[:n]):
                bold = head or j == table.verdict_col
                pdf.set_font(_SANS, "B" if bold else "", size)
                text = str(c)
                whole = pdf.get_string_width(text)
                # a verdict stays on one line; elsewhere the longest word is the minimum
                words = [text] if j == table.verdict_col and not head else text.split() or [""]
                lo[j] = max(lo[j], max(pdf.get_string_width(w) for w in words))
                nat[j] = max(nat[j], whole)
    extra = 2 * _PAD + _SLACK
    return [w + extra for w in lo], [w + extra for w in nat]


def table_layout(pdf: FPDF, table: Table, width: float) -> tuple[float, list[float], bool]:
    """Font size and column widths (mm) of a table ``width`` mm wide at most.

    The largest of :data:`TABLE_SIZES` at which every column holds its longest word, so
    that no word breaks inside; the room beyond that goes to the columns in proportion to
    how much more their longest cell needs.  ``fits`` is False when even the smallest size
    cannot hold the longest words (the widths are then the narrowest, scaled to the page).
    """
    for size in TABLE_SIZES:
        lo, nat = _widths_at(pdf, table, size)
        if sum(lo) <= width:
            break
    else:
        scale = width / sum(lo)
        return TABLE_SIZES[-1], [w * scale for w in lo], False
    if sum(nat) <= width:
        return size, nat, True
    room, want = width - sum(lo), [b - a for a, b in zip(lo, nat, strict=True)]
    total = sum(want)
    return size, [a + room * w / total for a, w in zip(lo, want, strict=True)], True


def table_problems(doc: Document) -> list[str]:
    """Every table of ``doc`` that cannot fit the PDF page without breaking a word."""
    pdf = _new_pdf()
    pdf.add_page()
    return [f"{s.title}: table {', '.join(map(str, b.head))[:60]}"
            for s in doc.sections for b in s.blocks
            if isinstance(b, Table) and not table_layout(pdf, b, pdf.epw)[2]]


def _verdict_style(text: str, size: float) -> FontFace:
    fg, bg = VERDICT_COLOURS[verdict_category(text)]
    return FontFace(emphasis="BOLD", color=fg, fill_color=bg, size_pt=size)


def _table(pdf: FPDF, b: Table) -> None:
    size, widths, _ = table_layout(pdf, b, pdf.epw)
    pdf.set_font(_SANS, size=size)
    note_style = FontFace(emphasis="ITALICS", color=(70, 70, 70), size_pt=max(size - 0.5, 6))
    with pdf.table(col_widths=widths, width=min(sum(widths), pdf.epw), align="LEFT",
                   text_align="LEFT",
                   line_height=size * 0.5, padding=_PAD, first_row_as_headings=True) as t:
        row = t.row()
        for h in b.head:
            row.cell(str(h))
        for i, r in enumerate(b.rows):
            row = t.row()
            for j, c in enumerate(r):
                style = _verdict_style(str(c), size) if j == b.verdict_col else None
                row.cell(str(c), style=style)
            if b.notes and b.notes[i]:
                t.row().cell(b.notes[i], colspan=len(b.head), style=note_style)
    if b.caption:
        pdf.set_font(_SANS, size=8)
        pdf.multi_cell(0, 4, b.caption, new_x="LMARGIN", new_y="NEXT")


def _svg_aspect(svg: bytes) -> float:
    """Height / width of an SVG from its root element's ``width`` and ``height``."""
    import re

    head = svg[:2000].decode("utf-8", "replace")
    m = re.search(r'<svg[^>]*?\bwidth="([\d.]+)[a-z]*"[^>]*?\bheight="([\d.]+)[a-z]*"', head,
                  flags=re.S)
    return float(m.group(2)) / float(m.group(1)) if m else 0.75


def render_pdf(doc: Document) -> bytes:
    """Render the document as PDF bytes."""
    logging.getLogger("fpdf.svg").setLevel(logging.ERROR)  # <metadata> tags are ignored, fine
    pdf = _new_pdf(doc.title)
    pdf.set_auto_page_break(True, margin=15)
    pdf.add_page()
    pdf.set_font(_SANS, "B", 16)
    pdf.multi_cell(0, 8, doc.title, new_x="LMARGIN", new_y="NEXT")
    pdf.set_font(_SANS, size=10)
    pdf.multi_cell(0, 5, doc.subtitle, new_x="LMARGIN", new_y="NEXT")
    pdf.ln(3)
    width = pdf.epw
    for i, s in enumerate(doc.sections, 1):
        if s.new_page:
            pdf.add_page()
        elif i > 1:
            pdf.ln(4)
        pdf.set_font(_SANS, "B", 13)
        pdf.multi_cell(0, 7, f"{i}. {s.title}", new_x="LMARGIN", new_y="NEXT")
        pdf.ln(1)
        for b in s.blocks:
            if isinstance(b, Paragraph):
                pdf.set_font(_SANS, size=9.5)
                pdf.multi_cell(0, 4.8, b.text, new_x="LMARGIN", new_y="NEXT")
                pdf.ln(1.5)
            elif isinstance(b, Equation):
                pdf.set_font("dvm", size=8.5)
                pdf.set_fill_color(245, 245, 245)
                pdf.multi_cell(0, 4.5, b.text, fill=True, new_x="LMARGIN", new_y="NEXT")
                pdf.ln(1.5)
            elif isinstance(b, Table):
                _table(pdf, b)
                pdf.ln(2)
            elif isinstance(b, Figure):
                # as wide as the text (at most 175 mm), as tall as a page leaves room for
                # its caption; on a new page when it does not fit below the text
                aspect = _svg_aspect(b.svg_text or b.svg)
                w = min(width, 175, (pdf.eph - 14) / aspect)
                if pdf.get_y() + w * aspect > pdf.h - pdf.b_margin - 8:
                    pdf.add_page()
                # SVG elements without an explicit fill (Matplotlib's glyphs) take the
                # document's current fill colour: reset it, or text comes out grey
                pdf.set_fill_color(0, 0, 0)
                pdf.set_draw_color(0, 0, 0)
                pdf.image(io.BytesIO(b.svg_text or b.svg), w=w, x=pdf.l_margin + (width - w) / 2)
                if b.caption:
                    pdf.set_font(_SANS, size=8)
                    pdf.multi_cell(0, 4, b.caption, new_x="LMARGIN", new_y="NEXT")
                pdf.ln(2)
            else:  # pragma: no cover
                raise TypeError(f"unknown block {type(b).__name__}")
    return bytes(pdf.output())
