"""The design-review report: both formats from one content model, complete and readable."""

from __future__ import annotations

import html.parser
import io

import pytest
from pypdf import PdfReader

from workbench.shell.cli import main
from workbench.shell.report import build
from workbench.shell.report.content import (VERDICT_COLOURS, VERDICTS, Figure, Paragraph,
                                            Table, verdict_category)
from workbench.shell.report.html import render_html
from workbench.shell.report.pdf import render_pdf, table_layout, table_problems


@pytest.fixture(scope="module")
def document():
    return build.build_document(build.ReportOptions(runs=2, seed=1))


@pytest.fixture(scope="module")
def rendered(document):
    return render_html(document), render_pdf(document)


def _figures(doc) -> int:
    return sum(isinstance(b, Figure) for s in doc.sections for b in s.blocks)


def test_every_section_in_order(document):
    assert [s.title for s in document.sections] == [build.SUMMARY_TITLE, *build.SECTION_TITLES]


def _claims(document) -> Table:
    return next(b for b in document.sections[1].blocks if isinstance(b, Table))


class _Collector(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.stack, self.figures_with_svg, self.tables, self.scripts, self.links = [], 0, 0, 0, []

    def handle_starttag(self, tag, attrs):
        self.stack.append(tag)
        if tag == "svg" and "figure" in self.stack:
            self.figures_with_svg += 1
        self.tables += tag == "table"
        self.scripts += tag == "script"
        self.links += [v for k, v in attrs if k in ("src", "href") and v and not v.startswith("#")]

    def handle_endtag(self, tag):
        while self.stack and self.stack.pop() != tag:
            pass


def test_html_parses_and_inlines_every_figure(document, rendered):
    html_bytes, _ = rendered
    p = _Collector()
    p.feed(html_bytes.decode("utf-8"))
    n_fig = _figures(document)
    assert n_fig >= 8
    assert p.figures_with_svg >= n_fig  # every figure inline (an SVG may nest further svg tags)
    assert p.tables == sum(isinstance(b, Table) for s in document.sections for b in s.blocks)
    assert p.scripts == 0 and p.links == []  # self-contained: nothing to fetch


def test_pdf_text_has_findings_and_every_section(document, rendered):
    _, pdf = rendered
    reader = PdfReader(io.BytesIO(pdf))
    text = " ".join(page.extract_text() for page in reader.pages)
    flat = " ".join(text.split())
    for i, title in enumerate([build.SUMMARY_TITLE, *build.SECTION_TITLES], 1):
        assert f"{i}. {title}" in flat, title
    findings = _claims(document)
    assert findings.head[0] == "claim"
    assert len(findings.rows) >= 8
    for row in findings.rows:  # each claim, as selectable text
        assert " ".join(row[0].split())[:25] in flat, row[0]
    # figures are vector: each SVG becomes page content, not an embedded raster image
    images = sum(len(page.images) for page in reader.pages)
    assert images == 0


def test_findings_cover_the_paper_claims(document):
    claims = " | ".join(r[0] for r in _claims(document).rows).lower()
    for key in ("third-order astatism", "forcing link", "not worse than kalman",
                "calibration and gv correction", "not inferior to kalman", "autonomous"):
        assert key in claims, key
    table = _claims(document)
    assert [r[2] for r in table.rows] and all(r[2] in VERDICTS for r in table.rows)
    # every short row has its reasoning in the note under it
    assert len(table.notes) == len(table.rows) and all("Paper:" in n for n in table.notes)


def test_cli_writes_both_files(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(build, "SECTION_BUILDERS", build.SECTION_BUILDERS[:3])
    assert main(["report", "--out", str(tmp_path), "--runs", "1", "--seed", "3"]) == 0
    out = capsys.readouterr()
    assert (tmp_path / "report.html").stat().st_size > 10_000
    assert (tmp_path / "report.pdf").read_bytes()[:5] == b"%PDF-"
    assert str(tmp_path / "report.pdf") in out.out and "[report" in out.err  # progress on stderr
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("bad", [["--format", "docx"], ["--runs", "0"], ["--seed", "-1"]])
def test_bad_options_exit_2(bad, tmp_path, capsys):
    assert main(["report", "--out", str(tmp_path), *bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- page 1 and layout

def _pdf_pages(rendered) -> list[str]:
    return [" ".join(p.extract_text().split()) for p in PdfReader(io.BytesIO(rendered[1])).pages]


def test_first_page_is_the_summary(rendered):
    pages = _pdf_pages(rendered)
    first = pages[0]
    assert first.index("1. Summary") < first.index("Verdicts counted")
    for part in ("The design at a glance", "The recordings at a glance", "inclination RMS"):
        assert part in first, part
    assert "2. Claims" not in first and "2. Claims" in pages[1]     # the claims follow


def test_the_recordings_at_a_glance_name_the_log_chosen_default(document):
    """Each recording's row shows the estimator the replay chose for that log: the closed
    deck where the log has GNSS velocity (NaveGo, ArduPilot), the any-orientation scheme on
    BROAD (no GNSS)."""
    from workbench.evaluation.replay.settings import DEFAULT_ESTIMATOR

    recs = build._facts(document.sections, "recordings")
    by_kind = {r["label"].split()[0]: r["default"] for r in recs}
    assert by_kind["NaveGo"] == by_kind["ArduPilot"] == "double_deck"
    assert {r["default"] for r in recs if r["label"].startswith("BROAD")} == {DEFAULT_ESTIMATOR}
    glance = next(b for b in document.sections[0].blocks
                  if isinstance(b, Table) and b.head[0] == "recording")
    for row, r in zip(glance.rows, recs, strict=True):
        assert row[0] == r["label"] and row[1].startswith(r["default"] + " ")


def test_verdicts_counted_and_categorised(document):
    summary = document.sections[0]
    count = next(b for b in summary.blocks if isinstance(b, Table) and b.head[0] == "verdict")
    counted = {r[0]: int(r[1]) for r in count.rows}
    claims = [r[2] for r in _claims(document).rows]
    assert list(counted) == list(VERDICTS)
    assert counted == {v: claims.count(v) for v in VERDICTS}
    assert verdict_category("not significant (threshold ×1.5)") == "not confirmed"
    assert verdict_category("partly (3/6)") == "partly"
    assert verdict_category("wrong") == "wrong"


def test_verdict_colours_are_the_same_in_both_formats(document, rendered):
    html_text = rendered[0].decode("utf-8")
    streams = b"".join(p.get_contents().get_data()
                       for p in PdfReader(io.BytesIO(rendered[1])).pages[:3])
    import re

    # fpdf2 writes a fill colour as three fractions and "rg"
    fills = [tuple(float(x) for x in m.split())
             for m in re.findall(rb"((?:[\d.]+ ){2}[\d.]+) rg", streams)]
    used = {r[2] for r in _claims(document).rows}
    assert len(used) >= 3
    for v in used:
        fg, bg = VERDICT_COLOURS[v]
        assert "background: #{:02x}{:02x}{:02x}".format(*bg) in html_text, v
        assert any(max(abs(a - c / 255) for a, c in zip(f, bg, strict=True)) < 1e-3
                   for f in fills), v


def _names(document) -> set[str]:
    from workbench.evaluation import replay as lib
    from workbench.evaluation.peers.attitude import PEERS

    cells = {c for s in document.sections for b in s.blocks if isinstance(b, Table)
             for r in b.rows for c in r[:2]}
    names = {n for n in (*lib.ESTIMATORS, *PEERS) if n in cells or f"{n} (peer)" in cells}
    key = next((b for s in document.sections for b in s.blocks
                if isinstance(b, Table) and b.head[:2] == ["label", "recording"]), None)
    if key is not None:
        names |= {r[1].rstrip(" *") for r in key.rows}
    return names


def test_every_estimator_and_recording_name_is_whole_in_the_pdf(document, rendered):
    names = _names(document)
    assert len(names) >= 5
    flat = " ".join(_pdf_pages(rendered))
    for n in names:          # a name broken inside a word would carry a space
        assert n in flat, n


def test_no_table_wider_than_the_page(document):
    assert table_problems(document) == []
    from workbench.shell.report.pdf import _new_pdf

    pdf = _new_pdf()
    pdf.add_page()
    for s in document.sections:
        for b in s.blocks:
            if isinstance(b, Table):
                size, widths, fits = table_layout(pdf, b, pdf.epw)
                assert fits and sum(widths) <= pdf.epw + 1e-6, (s.title, b.head)


def test_no_raw_python_structures(document):
    import re

    # a dict or a list of dicts printed by Python, or its constants (a matrix in brackets
    # is mathematics, not a raw structure)
    raw = re.compile(r"\{'|\[\{|'\s*:\s|\bNone\b|\bTrue\b|\bFalse\b")
    for s in document.sections:
        for b in s.blocks:
            cells = ([*b.head, *(c for r in b.rows for c in r), b.caption]
                     if isinstance(b, Table) else [getattr(b, "text", "")])
            for c in cells:
                assert not raw.search(str(c)), (s.title, c)


def test_every_recording_score_says_whole_run_or_settled(document):
    recs = next(s for s in document.sections if s.title == "Real recordings")
    for b in recs.blocks:
        if isinstance(b, Table) and any(w in (b.caption + " ".join(b.head)).lower()
                                        for w in ("rms", "error")):
            text = (b.caption + " " + " ".join(b.head)).lower()
            assert "whole-run" in text or "settled" in text, b.caption
    summary = document.sections[0]
    for b in summary.blocks:
        if isinstance(b, (Table, Figure)) and "inclination" in b.caption:
            assert "whole-run" in b.caption.lower() or "settled" in b.caption.lower()
        if isinstance(b, Paragraph) and "°" in b.text:
            assert "settled" in b.text.lower() or "whole-run" in b.text.lower()


def test_no_html_table_needs_more_than_the_page(document):
    """The HTML page is 62rem (992 px) wide; a table's narrowest layout (its longest word
    per column at the CSS font, .85rem of 16 px, plus the cells' padding) must fit in it."""
    from workbench.shell.report import pdf as P

    pdf = P._new_pdf()
    pdf.add_page()
    px_per_mm, font_pt, pad_px = 96 / 25.4, 0.85 * 16 * 0.75, 2 * 8 + 1   # CSS padding, rule
    pdf_pad_mm = 2 * P._PAD + P._SLACK
    for s in document.sections:
        for b in s.blocks:
            if isinstance(b, Table):
                lo, _ = P._widths_at(pdf, b, font_pt)
                need = sum((w - pdf_pad_mm) * px_per_mm + pad_px for w in lo)
                assert need <= 992, (s.title, b.head, round(need))
