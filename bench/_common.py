"""Settings every benchmark shares: quick mode, thread count, and goal checks.

``make bench`` runs the suite at 2 and at 1 thread(s).  The issues state their speed goals for
2 threads, so :func:`assert_goal` checks a goal only in the 2-thread, full-size run; in the other
runs it records the figure without failing.
"""

from __future__ import annotations

import os

#: ``PHYSIM_BENCH_QUICK=1`` (``make bench-quick``): small sizes, a smoke run only.
QUICK = os.environ.get("PHYSIM_BENCH_QUICK") == "1"


def threads() -> int:
    """The Numba thread count of this run."""
    import numba

    return numba.get_num_threads()


def assert_goal(ok: bool, message: str) -> None:
    """Fail the benchmark when a stated 2-thread goal is missed (full-size 2-thread runs only)."""
    if threads() == 2 and not QUICK:
        assert ok, message


def run_script(script: str, *arguments: str, empty_cache: bool = False) -> dict:
    """Run ``python -c script arguments`` in a fresh interpreter; the JSON object its last line prints.

    ``PYTHONDONTWRITEBYTECODE`` is dropped, since an installed package has its bytecode; with
    ``empty_cache`` the process gets a new, empty ``NUMBA_CACHE_DIR`` (a cold start).
    """
    import json
    import subprocess
    import sys
    import tempfile

    environment = {key: value for key, value in os.environ.items() if key != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as cache:
        if empty_cache:
            environment["NUMBA_CACHE_DIR"] = cache
        output = subprocess.run([sys.executable, "-c", script, *arguments], env=environment, check=True,
                                capture_output=True, text=True).stdout
    return json.loads(output.strip().splitlines()[-1])
