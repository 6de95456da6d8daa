"""benchmarks/doc_tables.py: which tables a docs section holds, and which of a report's it checks."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "doc_tables.py"

REPORT = """# ermrl report
## Runs: 1 done
| run | status |
|---|---|
| a | missing |

## Table 1 (final evaluation return): mean ± std
| | X |
|---|---|
| SAC | 1 |

## Verdicts on X: the declared comparisons (last:5)
| | verdict |
|---|---|
| A > B | not distinguishable |
"""

DOC = """# Page
## Results: X
| | X |
|---|---|
| SAC | 1 |

```bash
# a comment in a code block is not a heading
```

| | verdict |
|---|---|
| A > B | not distinguishable |

### Seeds 25-70 only
| | verdict |
|---|---|
| A > B | VERDICT |

## Next
| unrelated |
|---|
"""


def check(tmp_path, header, verdict="not distinguishable", *extra):
    (tmp_path / "r").mkdir(exist_ok=True)
    (tmp_path / "r" / "report.md").write_text(REPORT)
    (tmp_path / "doc.md").write_text(DOC.replace("VERDICT", verdict))
    out = subprocess.run([sys.executable, SCRIPT, tmp_path / "doc.md", header, tmp_path / "r",
                          *extra], capture_output=True, text=True)
    return out.returncode, out.stdout.strip()


def test_a_section_ends_at_its_first_subsection(tmp_path):
    assert check(tmp_path, "## Results: X") == (0, "2 tables; differ: none")


def test_only_keeps_the_named_report_tables(tmp_path):
    assert check(tmp_path, "### Seeds 25-70 only", "not distinguishable", "--only", "Verdicts") \
        == (0, "1 tables; differ: none")
    assert check(tmp_path, "### Seeds 25-70 only", "ahead", "--only", "Verdicts") \
        == (1, "1 tables; differ: 1")
    assert check(tmp_path, "### Seeds 25-70 only") == (1, "the section has 1 tables, the report 2")


def test_write_puts_the_report_tables_in_place(tmp_path):
    assert check(tmp_path, "### Seeds 25-70 only", "ahead", "--only", "Verdicts", "--write") \
        == (0, "1 tables; rewritten: 1")
    assert "| A > B | not distinguishable |" in (tmp_path / "doc.md").read_text().split(
        "### Seeds 25-70 only")[1]
    assert "| unrelated |" in (tmp_path / "doc.md").read_text()
