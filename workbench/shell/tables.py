"""Plain-text tables for the terminal summaries."""

from __future__ import annotations

__all__ = ["text_table"]


def text_table(head: list[str], rows: list[list[str]]) -> str:
    """Left-aligned fixed-width table with a rule under the header."""
    cols = [head] + rows
    widths = [max(len(str(r[i])) for r in cols) for i in range(len(head))]
    fmt = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(head), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows])
