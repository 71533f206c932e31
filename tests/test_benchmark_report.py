"""docs/benchmarks.md was generated from the benchmark JSON under bench/results/.

The expected cells are recomputed here from the raw JSON (mean seconds -> ms, 3 significant
digits), independently of bench/report.py, and looked up in the row of that benchmark.
"""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = sorted((ROOT / "bench" / "results").glob("*/threads2*.json"))


def table_rows(text):
    return [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("| benchmark")]


def test_report_cells_match_the_json():
    report = (ROOT / "docs" / "benchmarks.md").read_text()
    rows = table_rows(report)
    checked = 0
    for path in RESULTS:
        machine = path.parent.name
        assert f"bench/results/{machine}/" in report
        entries = json.loads(path.read_text())["benchmarks"]
        for entry in entries[:: max(1, len(entries) // 6)]:  # a few cells from each file
            two_threads_ms = f"{entry['stats']['mean'] * 1e3:.3g}"
            matching = [row for row in rows if row[0] == entry["name"]]
            assert matching, entry["name"]
            assert any(row[3] == two_threads_ms for row in matching), (entry["name"], two_threads_ms)
            checked += 1
    assert checked >= 3
