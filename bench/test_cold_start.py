"""Cold start: the first step of each default scene in a fresh process with an empty Numba cache.

Goals (issue 26): each scene's import + build + first step within 20 s on 2 cores, all three in
one process within 45 s.  Every round is one fresh interpreter with a new empty
``NUMBA_CACHE_DIR``, so nothing is warm but the operating system's file cache; one round per
case (each is tens of seconds).  Besides the wall time, the script in the subprocess listens to
Numba's ``numba:compile`` events and reports the compile time of each kernel without its callees
(process CPU seconds), which says where a first run goes.
"""

from __future__ import annotations

import pytest

from bench._common import assert_goal, run_script

SCENE_GOAL_SECONDS = 20.0
ALL_GOAL_SECONDS = 45.0
SCENES = ("granular", "cradle", "cloth")

SCRIPT = """
import json, sys, time
from collections import defaultdict
started = time.perf_counter()
from numba.core import event

class Compiles(event.Listener):
    def __init__(self):
        self.open, self.seconds = [], defaultdict(float)
    def on_start(self, ev):
        self.open.append([time.process_time(), 0.0])
    def on_end(self, ev):
        start, callees = self.open.pop()
        total = time.process_time() - start
        function = ev.data["dispatcher"].py_func
        self.seconds[f"{function.__module__}.{function.__qualname__}"] += total - callees
        if self.open:
            self.open[-1][1] += total

compiles = Compiles()
event.register("numba:compile", compiles)
import physim
for name in sys.argv[1:]:
    scene = {"granular": physim.scenes.Granular, "cradle": physim.scenes.NewtonsCradle,
             "cloth": physim.scenes.Cloth}[name]()
    scene.step(1 / 60)
seconds = time.perf_counter() - started
top = sorted(compiles.seconds.items(), key=lambda item: -item[1])[:12]
print(json.dumps({"seconds": seconds, "kernels": {k: round(v, 2) for k, v in top},
                  "compiled": round(sum(compiles.seconds.values()), 1)}))
"""


def _report(benchmark, result: dict, label: str, goal: float) -> None:
    benchmark.extra_info.update(first_step_seconds=round(result["seconds"], 2), compile_cpu_seconds=result["compiled"],
                                slowest_kernels=result["kernels"], goal_seconds=goal)
    kernels = ", ".join(f"{name.rsplit('.', 1)[-1]} {value:.1f}" for name, value in list(result["kernels"].items())[:6])
    print(f"\ncold start, {label}: {result['seconds']:.1f} s to the first step (goal <= {goal:g} s); "
          f"{result['compiled']:.1f} s CPU compiling, most in: {kernels}")
    assert_goal(result["seconds"] <= goal, f"cold start {label}: {result['seconds']:.1f} s > {goal:g} s")


@pytest.mark.parametrize("scene", SCENES)
def test_cold_first_step(benchmark, scene):
    benchmark.group = "cold start: first step, empty Numba cache"
    results = []
    benchmark.pedantic(lambda: results.append(run_script(SCRIPT, scene, empty_cache=True)), rounds=1, iterations=1, warmup_rounds=0)
    _report(benchmark, results[0], scene, SCENE_GOAL_SECONDS)


def test_cold_first_step_of_every_scene_in_one_process(benchmark):
    benchmark.group = "cold start: first step, empty Numba cache"
    results = []
    benchmark.pedantic(lambda: results.append(run_script(SCRIPT, *SCENES, empty_cache=True)), rounds=1, iterations=1, warmup_rounds=0)
    _report(benchmark, results[0], "all three scenes", ALL_GOAL_SECONDS)
