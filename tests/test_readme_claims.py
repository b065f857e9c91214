"""Every number in the README's results table is the one the committed report prints.

The README quotes docs/results/table6.md, table7.md, table8.md and table8-total.md; a report rerun without the
README updated (or a README edited by hand) fails here. The parser reads the reports' markdown
tables by their header cells, not by line numbers."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TRACKS = {"table6": ("race1", "race2", "race3"), "table7": ("race1_slung_load", "race2_slung_load", "race3_slung_load")}
OURS, SOTA = "tightly-coupled", "loosely-coupled"


def markdown_tables(text: str) -> list[list[dict[str, str]]]:
    """Every table of a markdown text as a list of rows, each a dict header cell -> cell."""
    tables, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            block.append([c.strip() for c in line.strip().strip("|").split("|")])
            continue
        if len(block) > 2:
            header = block[0]
            tables.append([dict(zip(header, row)) for row in block[2:]])
        block = []
    return tables


def readme_results() -> dict[str, list[str]]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Results", 1)[1].split("\n## ", 1)[0]
    (table,) = [t for t in markdown_tables(section) if t and "ours (tightly-coupled)" in t[0]]
    return {row[""]: [row["ours (tightly-coupled)"], row["SOTA (loosely-coupled)"]] for row in table}


def race_cells(report: str, which: str, controller: str) -> str:
    """'a / b / c' over the three tracks, as the README writes them, read from the report:
    ``which`` = "norm" or "axis" (the readings table) or "heading" (the main table)."""
    tables = [t for t in markdown_tables((ROOT / "docs/results" / f"{report}.md").read_text()) if "track" in t[0]]
    main, readings = tables[0], tables[1]
    out = []
    for track in TRACKS[report]:
        row = next(r for r in (readings if which != "heading" else main) if r["track"] == track)
        cell = row[controller]
        if not re.match(r"^[\d.]+ / [\d.]+$", cell):
            out.append("fail")
            continue
        a, b = cell.split(" / ")
        out.append({"norm": a, "axis": b, "heading": b}[which])
    return " / ".join(out)


def table8_mean(which: str, controller: str, report: str = "table8", level: str = "baseline") -> str:
    name = {OURS: "ours", SOTA: "SOTA"}[controller]
    tables = markdown_tables((ROOT / "docs/results" / f"{report}.md").read_text())
    readings = next(t for t in tables if f"{name} {which}" in t[0])
    row = next(r for r in readings if r["level"] == level)
    return row[f"{name} {which}"].split("±")[0]


def expected(label: str, controller: str) -> str:
    if label.startswith("Table VIII"):
        level = re.search(r"Table VIII (\S+ N|baseline)", label).group(1).replace(" N", "")
        report = "table8-total" if "A in total" in label else "table8"
        which = "axis" if "per-axis" in label else "norm"
        return table8_mean(which, controller, report, "baseline" if level == "baseline" else f"force{level}")
    report = "table7" if "slung load" in label else "table6"
    which = "heading" if "heading" in label else "axis" if "per-axis" in label else "norm"
    return race_cells(report, which, controller)


def test_the_readme_quotes_every_result_row_from_its_report():
    rows = readme_results()
    assert len(rows) >= 5, rows
    for label, (ours, sota) in rows.items():
        assert ours == expected(label, OURS), label
        assert sota == expected(label, SOTA), label


def test_the_parser_reads_what_a_reader_sees():
    t = markdown_tables("x\n| a | b |\n|---|---|\n| 1 | 2 / 3 |\n\n| c |\n|---|\n| 4 |\n")
    assert t == [[{"a": "1", "b": "2 / 3"}], [{"c": "4"}]]
    with pytest.raises(StopIteration):
        next(r for r in t[0] if r["a"] == "9")
