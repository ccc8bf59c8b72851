"""Document model shared by the HTML and PDF renderers (one source of content)."""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import matplotlib

__all__ = ["Paragraph", "Equation", "Table", "Figure", "Section", "Document", "figure_svg"]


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
    """A table of text cells; ``head`` names the columns."""

    head: list[str]
    rows: list[list[str]]
    caption: str = ""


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
    return fig.get_tightbbox(get()).padded(matplotlib.rcParams["savefig.pad_inches"])


@dataclass
class Section:
    title: str
    blocks: list = field(default_factory=list)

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
