"""`make bench`: run every benchmark at 2 and 1 threads, redraw every chart, regenerate the report.

Steps (each a subprocess, so ``NUMBA_NUM_THREADS`` is fixed before Numba starts):

1. ``pytest bench/ --benchmark-only`` with ``NUMBA_NUM_THREADS=2``, then ``=1``; the JSON goes to
   ``bench/results/<machine>/threads2.json`` and ``threads1.json``;
2. every ``bench/chart_*.py`` (``python -m bench.chart_x``) writes its PNGs into docs/img/;
3. :mod:`bench.report` turns the two JSON files into docs/benchmarks.md.

``--quick`` sets ``PHYSIM_BENCH_QUICK=1`` (benchmarks and charts use their small sizes) and
passes ``--quick`` to the chart scripts: a smoke run in a few minutes, not figures to publish.
Goals stated for 2 threads are asserted only in the 2-thread run.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def machine_name() -> str:
    """A stable name for this kind of machine: architecture, CPU count and CPU model."""
    model = platform.processor() or "cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1]
                break
    except OSError:
        pass
    slug = re.sub(r"[^a-z0-9]+", "-", re.sub(r"\(r\)|\(tm\)|processor|cpu", "", model.lower())).strip("-")
    return f"{platform.machine()}-{os.cpu_count()}cpu-{slug or 'unknown'}"


def run(command: list[str], env: dict[str, str]) -> int:
    print("+", " ".join(command), flush=True)
    return subprocess.call(command, cwd=ROOT, env=env)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run physim's benchmarks and regenerate docs/.")
    parser.add_argument("--quick", action="store_true", help="small sizes, short sweeps (smoke run)")
    parser.add_argument("--threads", type=int, nargs="+", default=[2, 1], help="thread counts to run")
    parser.add_argument("-k", default=None, help="only benchmarks matching this pytest -k expression")
    parser.add_argument("--no-charts", action="store_true", help="skip the chart scripts")
    parser.add_argument("--part", default=None, help="name of a partial run (JSON threads<N>-PART.json)")
    args = parser.parse_args(argv)

    results = ROOT / "bench" / "results" / machine_name()
    results.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.quick:
        env["PHYSIM_BENCH_QUICK"] = "1"
    failures = []
    for threads in args.threads:
        name = f"threads{threads}" + (f"-{args.part}" if args.part else "") + ".json"
        command = [sys.executable, "-m", "pytest", "bench/", "--benchmark-only", "-p", "no:cacheprovider",
                   "-o", "addopts=", "-q", "-s", f"--benchmark-json={results / name}"]
        if args.k:
            command += ["-k", args.k]
        if run(command, {**env, "NUMBA_NUM_THREADS": str(threads)}) != 0:
            failures.append(f"benchmarks at {threads} thread(s)")
    if not args.no_charts:
        for chart in sorted((ROOT / "bench").glob("chart_*.py")):
            command = [sys.executable, "-m", f"bench.{chart.stem}"] + (["--quick"] if args.quick else [])
            if run(command, {**env, "NUMBA_NUM_THREADS": "2"}) != 0:
                failures.append(chart.name)
    command = "make bench-quick" if args.quick else "make bench"
    run([sys.executable, "-m", "bench.report", str(results), "--command", command], env)
    if failures:
        print("failed: " + ", ".join(failures), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
