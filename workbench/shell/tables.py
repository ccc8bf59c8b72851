"""Plain-text tables for the terminal summaries."""

from __future__ import annotations

__all__ = ["text_table"]


def text_table(head: list[str], rows: list[list[str]]) -> str:
    """Left-aligned fixed-width table with a rule under the header."""
    cols = [head] + rows
    widths = [max(len(str(r[i])) for r in cols) for i in range(len(head))]

    def fmt(r):
        # strict=False: a row may carry cells beyond the header's; they are not shown
        return "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=False)).rstrip()

    return "\n".join([fmt(head), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows])
