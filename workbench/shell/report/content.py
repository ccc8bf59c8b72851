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
    """A vector figure (SVG bytes) with a caption."""

    svg: bytes
    caption: str = ""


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


def figure_svg(fig: "matplotlib.figure.Figure") -> bytes:
    """Serialise a Matplotlib figure to byte-stable SVG (fixed hash salt, no date) and close it."""
    import matplotlib.pyplot as plt

    with matplotlib.rc_context({"svg.hashsalt": "workbench", "svg.fonttype": "path"}):
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
