"""Document model shared by the HTML and PDF renderers (one source of content)."""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import matplotlib

__all__ = ["Paragraph", "Equation", "Table", "Figure", "Section", "Document", "figure_svg",
           "VERDICTS", "VERDICT_COLOURS", "verdict_category"]

#: The four verdict categories, in the order the summary counts them.
VERDICTS = ("confirmed", "partly", "not confirmed", "wrong")
#: (text, fill) colours of each verdict, shared by the HTML and the PDF (RGB 0-255).
VERDICT_COLOURS = {
    "confirmed": ((20, 100, 40), (212, 240, 218)),
    "partly": ((120, 80, 0), (252, 236, 190)),
    "not confirmed": ((150, 55, 0), (255, 218, 190)),
    "wrong": ((150, 20, 20), (255, 205, 205)),
}


def verdict_category(verdict: str) -> str:
    """The category of a verdict text: one of :data:`VERDICTS`.

    ``"wrong"``, ``"not …"`` (not confirmed, not a good choice), ``"partly …"`` and
    ``"confirmed …"`` by their first words; anything else with a qualification is
    ``"partly"``.
    """
    v = " ".join(verdict.lower().split())
    if v.startswith("wrong"):
        return "wrong"
    if v.startswith("not"):
        return "not confirmed"
    if v.startswith("partly"):
        return "partly"
    if v.startswith("confirmed"):
        return "confirmed"
    return "partly"



@dataclass
class Paragraph:
    """Plain text (no markup)."""

    text: str


@dataclass
class Equation:
    """An equation in plain Unicode (readable offline in both formats)."""

    text: str


@dataclass
class Table:
    """A table of text cells; ``head`` names the columns.

    ``notes``: one text per row (or ``""``), shown under that row across the whole table
    (the long reasoning behind a short row).  ``verdict_col``: the column whose cells are
    verdicts, coloured by :func:`verdict_category` in both formats.
    """

    head: list[str]
    rows: list[list[str]]
    caption: str = ""
    notes: list[str] | None = None
    verdict_col: int | None = None


@dataclass
class Figure:
    """A vector figure with a caption.

    ``svg`` draws the glyphs as paths (the HTML: the same look in every browser);
    ``svg_text`` is the same figure with its text as ``<text>`` elements in DejaVu
    Sans (the PDF: fpdf2 draws a glyph-path figure about 8× slower, as it copies
    the glyph definition for every character, and the text stays selectable).
    """

    svg: bytes
    caption: str = ""
    svg_text: bytes | None = None

    @classmethod
    def of(cls, fig: "matplotlib.figure.Figure", caption: str = "") -> "Figure":
        """Both serialisations of a Matplotlib figure (:func:`figure_svg`), which is closed."""
        import matplotlib.pyplot as plt

        try:
            # the tight box once, for both: "tight" costs savefig an extra draw each time
            box = _tight_box(fig)
            return cls(figure_svg(fig, close=False, bbox=box), caption,
                       figure_svg(fig, text=True, close=False, bbox=box))
        finally:
            plt.close(fig)


def _tight_box(fig: "matplotlib.figure.Figure"):
    """The figure's tight bounding box (inches, padded as savefig pads it), or "tight"
    where the canvas has no renderer of its own (then savefig finds it itself)."""
    get = getattr(fig.canvas, "get_renderer", None)
    if get is None:
        return "tight"
    if fig.get_layout_engine() is not None:
        # a constrained or tight layout moves the axes at draw time: lay it out first, or the
        # box is the pre-layout one and the saved figure comes out clipped
        fig.draw_without_rendering()
    return fig.get_tightbbox(get()).padded(matplotlib.rcParams["savefig.pad_inches"])


@dataclass
class Section:
    """A titled run of blocks; ``facts`` carries the figures the summary page quotes;
    ``new_page``: the PDF starts it on a new page."""

    title: str
    blocks: list = field(default_factory=list)
    facts: dict = field(default_factory=dict)
    new_page: bool = False

    def add(self, block) -> "Section":
        self.blocks.append(block)
        return self


@dataclass
class Document:
    title: str
    subtitle: str
    sections: list[Section] = field(default_factory=list)


def figure_svg(fig: "matplotlib.figure.Figure", text: bool = False,
               close: bool = True, bbox="tight") -> bytes:
    """Serialise a Matplotlib figure to byte-stable SVG (fixed hash salt, no date).

    ``text``: text as ``<text>`` elements (``svg.fonttype = "none"``) instead of glyph
    paths.  ``close``: close the figure afterwards.  ``bbox``: savefig's
    ``bbox_inches`` (a ``Bbox`` in inches, or ``"tight"``).
    """
    import matplotlib.pyplot as plt

    with matplotlib.rc_context({"svg.hashsalt": "workbench",
                                "svg.fonttype": "none" if text else "path"}):
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches=bbox)
    if close:
        plt.close(fig)
    return buf.getvalue()
