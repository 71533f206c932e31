"""Run a script in a fresh interpreter with a given Numba thread count (for determinism tests).

NUMBA_NUM_THREADS is read once, when Numba starts, so each thread count needs its own process.
"""

import os
import subprocess
import sys


def output_with_threads(script: str, threads: int, **variables: str) -> str:
    """Standard output of ``python -c script`` run with ``NUMBA_NUM_THREADS=threads`` (and the
    further environment ``variables``)."""
    environment = {**os.environ, "NUMBA_NUM_THREADS": str(threads), **variables}
    return subprocess.run([sys.executable, "-c", script], env=environment, capture_output=True, text=True,
                          check=True).stdout
