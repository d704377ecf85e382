"""Extract the paper's numeric tables (1, 3, 4, 5, 6) from its Markdown text into CSV files.

    python reports/paper/extract_tables.py [PAPER.md]

The CSVs are written into the package ``impls/paper/`` (shipped in the wheel, read through
``impls.resources.paper_file``); ``reports/paper/`` holds links to them.

The CSVs are the paper's own numbers, kept as data so that every generated table can show
"paper vs. ours" without a number typed by hand. Bold markup (<b>…</b>) is stripped.
"""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

HERE = Path(__file__).parent
OUT = HERE.parents[1] / "impls" / "paper"
DEFAULT_PAPER = HERE.parents[2] / "shared" / "paper" / "conservative-value-priors.md"

#: output file -> (the first header cell, a word that appears in the header row)
TABLES = {
    "table1_d4rl.csv": ("Task", "CVP-SAC"),
    "table3_sac_hyperparameters.csv": ("Hyperparameter", "Value"),
    "table4_cvp_hyperparameters.csv": ("Task", "alpha"),
    "table5_mcq.csv": ("Task", "MCQ"),
    "table6_atac.csv": ("Task", "ATAC"),
}


def markdown_tables(text: str):
    block: list[str] = []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
        elif block:
            yield [[c.strip() for c in row.strip().strip("|").split("|")] for row in block if not set(row) <= set("|-: ")]
            block = []


def clean(cell: str) -> str:
    cell = re.sub(r"</?b>", "", cell)
    return cell.replace("$\\alpha$", "alpha").replace("$\\mu_Q$", "mu_Q").strip()


def main(argv=None) -> int:
    paper = Path((argv or sys.argv[1:] or [str(DEFAULT_PAPER)])[0])
    if not paper.exists():
        print(f"paper text not found at {paper}; pass its path as the first argument", file=sys.stderr)
        return 2
    tables = [[[clean(c) for c in row] for row in t] for t in markdown_tables(paper.read_text())]
    for name, (first, word) in TABLES.items():
        match = next(t for t in tables if t[0][0] == first and any(word in c for c in t[0]))
        with open(OUT / name, "w", newline="") as fh:
            csv.writer(fh).writerows(match)
        print(f"wrote {OUT / name}: {len(match) - 1} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
