"""A report from run folders someone else made (issue 43): hostile strings in every field of a
run folder that reaches a report, and the four output formats checked as a reader's tool would
see them. HTML: parsed, no element or attribute the report does not make. Markdown: no raw
HTML, every table keeps its columns. LaTeX: no command the report does not emit. CSV: no text
cell a spreadsheet would run as a formula. Files only inside the report folder."""

import csv
import json
import re
from html.parser import HTMLParser

import pytest

from ermrl.reports.report import ReportArgs
from ermrl.reports.report_html import make_report
from test_report import fake_run

pytestmark = pytest.mark.filterwarnings("ignore:Glyph")  # the corpus's CJK and control characters

HOSTILE = [
    "<img src=x onerror=alert(9)>",
    '"><script>alert(1)</script><a href="javascript:x">',
    "a|b||c",
    "**b** _i_ [l](http://x) ![p](y) `c`",
    r"\input{/etc/passwd}\def\x{1}",
    r"$\frac{1}{$ 50% #1 ^~ {}",
    '=HYPERLINK("http://x","y")',
    "+1+2",
    "@SUM(A1)",
    "two\nlines\r\nhere",
    "&lt;b&gt; &amp;",
    "../../../escape",
    "\u202eunicode\u00e4\u6f22",
]
TAGS = {"html", "head", "meta", "title", "style", "body", "h1", "h2", "p", "table", "tr", "th",
        "td", "b", "figure", "img", "figcaption", "a", "video"}
ATTRS = {"charset", "class", "id", "alt", "src", "href", "controls", "loop", "muted"}
LATEX = {"begin", "end", "centering", "caption", "toprule", "midrule", "bottomrule", "textbf",
         "pm", "textbackslash", "textasciicircum", "textasciitilde"}


class Elements(HTMLParser):
    def __init__(self):
        super().__init__()
        self.bad = []

    def handle_starttag(self, tag, attrs):
        if tag not in TAGS:
            self.bad.append(tag)
        for k, v in attrs:
            if k not in ATTRS:
                self.bad.append(f"{tag}[{k}]")
            elif k == "src" and not (v or "").startswith("data:"):
                self.bad.append(f"{tag}[src={v}]")
            elif k == "href" and (":" in (v or "") or "/" in (v or "")):
                self.bad.append(f"{tag}[href={v}]")


def _edit(run, change):
    info = json.loads((run / "config.json").read_text())
    change(info)
    (run / "config.json").write_text(json.dumps(info))


@pytest.fixture(scope="module")
def hostile_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile") / "runs <b>|x"
    for i, text in enumerate(HOSTILE):
        env = f"E{i}-v0"
        for s in (0, 1):
            for v in ("base", "erm"):
                name = fake_run(root, "td3", v, env, s, [0.0, 1.0 + i + s, 2.0 + s])
                _edit(root / name, lambda info, text=text, v=v: (
                    info["config"].update(env=text),
                    info.update(variant=text if v == "erm" else "base")))
    broken = fake_run(root, "sac", "base", "E0-v0", 0, [0.0, 1.0])
    (root / broken / "eval.csv").write_text(f"step,mean_return\n0,{HOSTILE[0]}\n1,2\n")
    out = root.parent / "report"
    assert make_report(ReportArgs(root, out=out, reps=100)) == 0
    return root.parent, out


def test_every_file_stays_in_the_report_folder(hostile_report):
    parent, out = hostile_report
    assert not any((parent / x).exists() for x in ("escape.png", "escape.svg"))
    assert all(p.parent == out for p in out.rglob("*") if p.is_file())


def test_html_has_only_the_reports_own_elements(hostile_report):
    _, out = hostile_report
    page = (out / "report.html").read_text()
    parser = Elements()
    parser.feed(page)
    assert parser.bad == []
    assert "<img src=x" not in page and "&lt;img src=x onerror=alert(9)&gt;" in page  # as text


def test_markdown_has_no_raw_html_and_tables_keep_their_columns(hostile_report):
    _, out = hostile_report
    for path in out.glob("*.md"):
        table = None
        for line in path.read_text().splitlines():
            plain = re.sub(r"\\.", "", line)  # what a backslash escapes is text
            assert not re.search(r"<[A-Za-z/!?]", plain), (path.name, line)
            assert not re.search(r"\]\(", plain) or line.startswith(("![", "_", "- [")), line
            if line.startswith("|"):
                n = plain.count("|")
                table = n if table is None else table
                assert n == table, (path.name, line)
            else:
                table = None


def test_latex_has_only_the_reports_own_commands(hostile_report):
    _, out = hostile_report
    for path in out.glob("*.tex"):
        text = path.read_text()
        assert set(re.findall(r"\\([A-Za-z]+)", text)) <= LATEX, path.name
        plain = re.sub(r"\\[{}]", "", text)
        assert plain.count("{") == plain.count("}"), path.name


def test_csv_cells_are_never_formulas(hostile_report):
    _, out = hostile_report
    for path in out.glob("*.csv"):
        with path.open(newline="") as f:
            for row in csv.reader(f):
                for cell in row:
                    if cell[:1] in ("=", "+", "-", "@", "\t", "\r"):
                        float(cell)  # a number is fine; a formula raises here


def test_the_damaged_run_is_listed_with_its_reason(hostile_report):
    _, out = hostile_report
    md = (out / "report.md").read_text()
    assert "sac-base-E0-v0-s0" in md and "eval.csv line 2 is garbled" in md
