"""Warm start: ``import physim``, and import + build + first step of each default scene.

Each round is a fresh interpreter (``python -c``) timed from inside with ``time.perf_counter``:
the figures are what a user's script pays before its first step, without the interpreter's own
start.  One untimed run first fills the caches (Numba's compiled kernels and Python's bytecode;
``PYTHONDONTWRITEBYTECODE`` is dropped for these processes, since an installed package has its
bytecode), so the rounds measure a warm start only; the cold start (compilation) is measured by
``bench/test_cold_start.py``.

Goals (issue 26): ``import physim`` < 0.2 s; import + ``Granular()`` / ``NewtonsCradle()`` /
``Cloth()`` + one 1/60 s step < 1 s, checked on the median of the rounds.  The benchmark's own
time per round is the whole process (interpreter start and exit included); the split into
import, build and first step is listed with it.

The baseline row is the floor under every scene: a process that imports NumPy and Numba and
calls one cached one-line kernel.  It pays Numba's import and the set-up of its compiler target
on the first cached load (which imports ``scipy.linalg`` for Numba's BLAS check when SciPy is
installed), as every scene does.
"""

from __future__ import annotations

import statistics

import pytest

from bench._common import QUICK, assert_goal, run_script

ROUNDS = 2 if QUICK else 7
IMPORT_GOAL_SECONDS = 0.2
FIRST_STEP_GOAL_SECONDS = 1.0
SCENES = {"granular": "Granular", "cradle": "NewtonsCradle", "cloth": "Cloth"}

IMPORT_SCRIPT = """
import json, time
start = time.perf_counter()
import physim
print(json.dumps({"import": time.perf_counter() - start}))
"""

SCENE_SCRIPT = """
import json, time
start = time.perf_counter()
import physim
imported = time.perf_counter()
scene = physim.scenes.%s()
built = time.perf_counter()
scene.step(1 / 60)
stepped = time.perf_counter()
print(json.dumps({"import": imported - start, "build": built - imported, "first step": stepped - built,
                  "total": stepped - start}))
"""


FLOOR_MODULE = """
import numba


@numba.njit(cache=True)
def one(x):
    return x + 1
"""

FLOOR_SCRIPT = """
import json, sys, time
start = time.perf_counter()
import numpy, numba
imported = time.perf_counter()
sys.path.insert(0, %r)
import startup_floor
startup_floor.one(1)
loaded = time.perf_counter()
print(json.dumps({"import": imported - start, "first cached load": loaded - imported, "total": loaded - start}))
"""


def timed_rounds(benchmark, script: str) -> dict[str, float]:
    """Warm the caches with one run, then time ``ROUNDS`` fresh processes; the median of each part (s)."""
    run_script(script)
    rounds = []
    benchmark.pedantic(lambda: rounds.append(run_script(script)), rounds=ROUNDS, iterations=1,
                       warmup_rounds=0)
    return {part: round(statistics.median(r[part] for r in rounds), 4) for part in rounds[0]}


def test_import_warm(benchmark):
    benchmark.group = "start-up: warm cache"
    medians = timed_rounds(benchmark, IMPORT_SCRIPT)
    benchmark.extra_info["size"] = "import physim"
    benchmark.extra_info["median_seconds"] = medians
    print(f"\nwarm import physim: {medians['import'] * 1e3:.1f} ms (median of {ROUNDS})")
    assert_goal(medians["import"] < IMPORT_GOAL_SECONDS,
                f"import physim took {medians['import']:.3f} s (goal < {IMPORT_GOAL_SECONDS} s)")


@pytest.mark.parametrize("scene", SCENES)
def test_first_step_warm(benchmark, scene):
    benchmark.group = "start-up: warm cache"
    medians = timed_rounds(benchmark, SCENE_SCRIPT % SCENES[scene])
    benchmark.extra_info["size"] = f"import + {SCENES[scene]}() + 1 step"
    benchmark.extra_info["median_seconds"] = medians
    print(f"\n{scene}: " + ", ".join(f"{part} {seconds:.3f} s" for part, seconds in medians.items())
          + f" (medians of {ROUNDS})")
    assert_goal(medians["total"] < FIRST_STEP_GOAL_SECONDS,
                f"{scene}: import + build + first step took {medians['total']:.3f} s "
                f"(goal < {FIRST_STEP_GOAL_SECONDS} s)")


def test_numba_floor_warm(benchmark, tmp_path):
    benchmark.group = "start-up: warm cache"
    (tmp_path / "startup_floor.py").write_text(FLOOR_MODULE)
    medians = timed_rounds(benchmark, FLOOR_SCRIPT % str(tmp_path))
    benchmark.extra_info["size"] = "import numpy, numba + 1 cached kernel"
    benchmark.extra_info["role"] = "baseline"
    benchmark.extra_info["median_seconds"] = medians
    print("\nNumba's floor: " + ", ".join(f"{part} {seconds:.3f} s" for part, seconds in medians.items())
          + f" (medians of {ROUNDS})")
