"""docs/benchmarks.md was generated from the benchmark JSON under bench/results/.

The expected cells are recomputed here from the raw JSON (median seconds -> ms, 3 significant
digits), independently of bench/report.py, and looked up in the row of that benchmark.
"""

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MACHINES = sorted(path for path in (ROOT / "bench" / "results").iterdir() if path.is_dir())


def two_thread_entries(machine: Path) -> list[dict]:
    """The 2-thread benchmarks the report shows: threads2.json, then partial re-runs
    threads2-<part>.json in name order, a later file's entry replacing an earlier one of that name."""
    by_name = {}
    for path in sorted(machine.glob("threads2.json")) + sorted(machine.glob("threads2-*.json")):
        for entry in json.loads(path.read_text())["benchmarks"]:
            by_name[entry["name"]] = entry
    return list(by_name.values())


def table_rows(text):
    return [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("| benchmark")]


def test_report_cells_match_the_json():
    report = (ROOT / "docs" / "benchmarks.md").read_text()
    rows = table_rows(report)
    checked = 0
    for machine in MACHINES:
        assert f"bench/results/{machine.name}/" in report
        entries = two_thread_entries(machine)
        for entry in entries[:: max(1, len(entries) // 6)]:  # a few cells from each machine
            two_threads_ms = f"{entry['stats']['median'] * 1e3:.3g}"
            matching = [row for row in rows if row[0] == entry["name"]]
            assert matching, entry["name"]
            assert any(row[3] == two_threads_ms for row in matching), (entry["name"], two_threads_ms)
            checked += 1
    assert checked >= 3
