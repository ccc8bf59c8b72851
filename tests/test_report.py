"""The design-review report: both formats from one content model, complete and readable."""

from __future__ import annotations

import html.parser
import io

import pytest
from pypdf import PdfReader

from workbench.shell.cli import main
from workbench.shell.report import build
from workbench.shell.report.content import Figure, Table
from workbench.shell.report.html import render_html
from workbench.shell.report.pdf import render_pdf


@pytest.fixture(scope="module")
def document():
    return build.build_document(build.ReportOptions(runs=2, seed=1))


@pytest.fixture(scope="module")
def rendered(document):
    return render_html(document), render_pdf(document)


def _figures(doc) -> int:
    return sum(isinstance(b, Figure) for s in doc.sections for b in s.blocks)


def test_every_section_in_order(document):
    assert [s.title for s in document.sections] == build.SECTION_TITLES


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
    for i, title in enumerate(build.SECTION_TITLES, 1):
        assert f"{i}. {title}" in flat, title
    findings = document.sections[0].blocks[1]
    assert isinstance(findings, Table) and findings.head[0] == "claim"
    assert len(findings.rows) >= 8
    for row in findings.rows:  # each claim, as selectable text
        assert " ".join(row[0].split())[:25] in flat, row[0]
    # figures are vector: each SVG becomes page content, not an embedded raster image
    images = sum(len(page.images) for page in reader.pages)
    assert images == 0


def test_findings_cover_the_paper_claims(document):
    claims = " | ".join(r[0] for r in document.sections[0].blocks[1].rows).lower()
    for key in ("third-order astatism", "forcing link", "not worse than kalman",
                "calibration and gv correction", "not inferior to kalman", "autonomous"):
        assert key in claims, key
    verdicts = [r[3] for r in document.sections[0].blocks[1].rows]
    assert all(v.strip() for v in verdicts)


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
