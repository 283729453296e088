"""report.html as a browser reads it: every table row as wide as its header, a formula with `|` in
one cell, figures that exist beside the page, a table of contents whose links land on headings."""
import re
import subprocess
import sys
from html.parser import HTMLParser

import pytest

from hdd_bench.reports.report_html import render
from hdd_bench.studies.paper import verdict_kind
from hdd_common.md_table import cell, header, row


class Page(HTMLParser):
    """What the tests look at: tables as rows of cell texts, ids, TOC links, image sources, title."""

    def __init__(self):
        super().__init__()
        self.tables, self.ids, self.toc_links, self.images, self.title = [], set(), [], [], ""
        self._cell = self._in_toc = self._in_title = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "nav":
            self._in_toc = True
        elif tag == "a" and self._in_toc:
            self.toc_links.append(a["href"])
        elif tag == "img":
            self.images.append(a["src"])
        elif tag == "title":
            self._in_title = True

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "nav":
            self._in_toc = False
        elif tag == "title":
            self._in_title = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_title:
            self.title += data


def parse(text: str) -> Page:
    page = Page()
    page.feed(text)
    page.close()
    return page


def assert_rows_as_wide_as_header(page: Page):
    assert page.tables
    for table in page.tables:
        assert table and table[0], table
        assert all(len(r) == len(table[0]) for r in table), table


def test_a_formula_with_bars_stays_in_its_cell():
    md = "\n".join(["# Campaign `x`", "", "## Chapter 4", "",
                    *header("quantity", "bench", "interpretation in force"),
                    row("PES, sine200 at 1 G [um]", 3.63, "loop model |S| l_h/w^2 gives 3.60 um"),
                    row("PES with observer", "0.6", "closed form |1+L_fb|/|1+L_dob| x bench fb; `|1 - Q z^-d|`"),
                    ""])
    assert cell("|S|") == r"\|S\|"
    page = parse(render(md, "Campaign x"))
    assert_rows_as_wide_as_header(page)
    (table,) = page.tables
    assert [len(r) for r in table] == [3, 3, 3]
    assert table[1][2] == "loop model |S| l_h/w^2 gives 3.60 um"
    assert table[2][2] == "closed form |1+L_fb|/|1+L_dob| x bench fb; |1 - Q z^-d|"
    assert page.title == "Campaign x"


def test_toc_nests_h3_under_h2_and_links_to_unique_ids():
    md = "# T\n\nintro\n\n## Figures\n\n### Chapter 2: the open loop\n\n## Figures\n\n#### not listed\n"
    text = render(md, "T")
    page = parse(text)
    assert page.toc_links == ["#figures", "#chapter-2-the-open-loop", "#figures-2"]
    assert set(page.toc_links) == {f"#{i}" for i in page.ids}
    # the contents come after the title and the opening lines, before the first section
    assert text.index("<p>intro</p>") < text.index("<nav") < text.index('<h2 id="figures">')
    assert re.search(r'<a href="#figures">Figures</a><ul><li><a href="#chapter-2', text)


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    """A one-run campaign (0.3 s of sine200, feedback only): the report's chapter-4 row carries the
    loop model's |S| formula, and the open loop brings a figure."""
    tmp = tmp_path_factory.mktemp("report_html")
    camp = tmp / "c.yaml"
    camp.write_text("campaign: tiny\nruns:\n  - profiles: [sine200]\n    controllers: [fb]\n"
                    "    bench: {duration_s: 0.3}\n")
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "campaign", str(camp), "--out", str(tmp / "out"),
                        "--quiet"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return tmp / "out"


def test_a_real_report_renders_cell_for_cell(tiny_report):
    md = (tiny_report / "report.md").read_text(encoding="utf-8")
    # as plain Markdown: the formula's bars are escaped, so the row splits into the header's eight cells
    (line,) = [ln for ln in md.splitlines() if "|S|" in ln.replace("\\|", "|") and ln.startswith("|")]
    assert len(re.split(r"(?<!\\)\|", line.strip())[1:-1]) == 8
    page = parse((tiny_report / "report.html").read_text(encoding="utf-8"))
    assert_rows_as_wide_as_header(page)
    (fb,) = [r for t in page.tables if t[0][0] == "quantity" for r in t if r[0].startswith("PES, sine200 at 1 G [um]")]
    model_um = float(re.fullmatch(r"loop model \|S\| l_h/w\^2 gives (\d+\.\d\d) um", fb[5]).group(1))
    # the cell holds the chapter-4 comparison itself: the loop model's |S| prediction matches the measured PES
    assert model_um == pytest.approx(float(fb[3]), rel=0.1)
    # every comparison says which way it goes, in one of the named verdicts
    compared = [r for t in page.tables if t[0][0] == "quantity" for r in t[1:]]
    assert compared and all(verdict_kind(r[7]) != "other" for r in compared)
    assert page.images and all((tiny_report / src).is_file() for src in page.images)
    assert page.toc_links and {link[1:] for link in page.toc_links} <= page.ids
    assert page.title == "Campaign tiny"
