"""PDF rendering with fpdf2 (pip only): selectable text, tables as text, vector (SVG) figures
with their text as text.

Text uses the DejaVu fonts that ship with Matplotlib, so Greek letters and
mathematical symbols render without any system library.  The creation date is
fixed so that the same content gives the same bytes.
"""

from __future__ import annotations

import datetime
import io
import logging
from pathlib import Path

import matplotlib
from fpdf import FPDF

from workbench.shell.report.content import Document, Equation, Figure, Paragraph, Table

__all__ = ["render_pdf"]

_FONT_DIR = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
#: Text font family: Matplotlib's DejaVu Sans, under the name its SVG text uses.
_SANS = "DejaVu Sans"
_EPOCH = datetime.datetime(2000, 1, 1, tzinfo=datetime.timezone.utc)


class _PDF(FPDF):
    def footer(self):
        self.set_y(-12)
        self.set_font(_SANS, size=8)
        self.cell(0, 8, f"{self.page_no()}", align="C")


def render_pdf(doc: Document) -> bytes:
    """Render the document as PDF bytes."""
    logging.getLogger("fpdf.svg").setLevel(logging.ERROR)  # <metadata> tags are ignored, fine
    pdf = _PDF(format="A4")
    pdf.set_creation_date(_EPOCH)
    pdf.set_title(doc.title)
    # one family for the text and the figures' <text> elements (Matplotlib names it so)
    for style, f in (("", "DejaVuSans.ttf"), ("B", "DejaVuSans-Bold.ttf"),
                     ("I", "DejaVuSans-Oblique.ttf"), ("BI", "DejaVuSans-BoldOblique.ttf")):
        pdf.add_font(_SANS, style, str(_FONT_DIR / f))
    pdf.add_font("dvm", "", str(_FONT_DIR / "DejaVuSansMono.ttf"))
    pdf.set_auto_page_break(True, margin=15)
    pdf.add_page()
    pdf.set_font(_SANS, "B", 16)
    pdf.multi_cell(0, 8, doc.title, new_x="LMARGIN", new_y="NEXT")
    pdf.set_font(_SANS, size=10)
    pdf.multi_cell(0, 5, doc.subtitle, new_x="LMARGIN", new_y="NEXT")
    pdf.ln(3)
    width = pdf.epw
    for i, s in enumerate(doc.sections, 1):
        if i > 1:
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
                pdf.set_font(_SANS, size=7.5 if len(b.head) > 5 else 8.5)
                with pdf.table(text_align="LEFT", line_height=4.2, padding=1,
                               first_row_as_headings=True) as t:
                    row = t.row()
                    for h in b.head:
                        row.cell(str(h))
                    for r in b.rows:
                        row = t.row()
                        for c in r:
                            row.cell(str(c))
                if b.caption:
                    pdf.set_font(_SANS, size=8)
                    pdf.multi_cell(0, 4, b.caption, new_x="LMARGIN", new_y="NEXT")
                pdf.ln(2)
            elif isinstance(b, Figure):
                if pdf.get_y() > pdf.h - 90:
                    pdf.add_page()
                # SVG elements without an explicit fill (Matplotlib's glyphs) take the
                # document's current fill colour: reset it, or text comes out grey
                pdf.set_fill_color(0, 0, 0)
                pdf.set_draw_color(0, 0, 0)
                pdf.image(io.BytesIO(b.svg_text or b.svg), w=min(width, 175))
                if b.caption:
                    pdf.set_font(_SANS, size=8)
                    pdf.multi_cell(0, 4, b.caption, new_x="LMARGIN", new_y="NEXT")
                pdf.ln(2)
            else:  # pragma: no cover
                raise TypeError(f"unknown block {type(b).__name__}")
    return bytes(pdf.output())
