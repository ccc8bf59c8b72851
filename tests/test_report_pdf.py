"""The PDF's figures: text as text (selectable, and fast for fpdf2), the HTML's as paths."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
from pypdf import PdfReader  # noqa: E402

from workbench.shell.report.content import Document, Figure, Section  # noqa: E402
from workbench.shell.report.pdf import render_pdf  # noqa: E402


def _figure() -> Figure:
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1, 2], [0, 1, 4])
    ax.set_xlabel("flight time zeta (s)")
    ax.set_ylabel("roll error φ (°)")
    ax.set_title("Bold title", fontweight="bold")
    return Figure.of(fig, caption="caption")


def test_figure_has_path_glyphs_for_html_and_text_for_pdf():
    f = _figure()
    assert b"<text" not in f.svg and b"<use" in f.svg          # glyphs as paths
    assert f.svg_text.count(b"<text") >= 4 and b"roll error" in f.svg_text
    assert plt.get_fignums() == []                              # the figure was closed


def test_pdf_figure_text_is_selectable_text():
    doc = Document("t", "s", [Section("one", [_figure()])])
    text = PdfReader(io.BytesIO(render_pdf(doc))).pages[0].extract_text()
    for label in ("flight time zeta (s)", "roll error φ (°)", "Bold title"):
        assert label in text, label


def test_pdf_falls_back_to_the_path_svg():
    f = _figure()
    doc = Document("t", "s", [Section("one", [Figure(f.svg, "c")])])
    text = PdfReader(io.BytesIO(render_pdf(doc))).pages[0].extract_text()
    assert "roll error" not in text            # glyph paths carry no text



def test_constrained_layout_figure_keeps_its_tight_box():
    import re

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), layout="constrained")
    for a in axs:
        a.plot([0, 1], [0, 1], label="a long legend entry " * 2)
        a.legend(loc="upper left", bbox_to_anchor=(1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")      # what "tight" alone gives

    def size(svg):
        return [float(x) for x in re.search(rb'width="([\d.]+)pt" height="([\d.]+)pt"',
                                            svg).groups()]
    f = Figure.of(fig)
    for svg in (f.svg, f.svg_text):
        assert size(svg) == pytest.approx(size(buf.getvalue()), abs=0.5)
