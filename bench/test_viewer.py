"""Viewer benchmarks: headless 1280x720 frame time per scene, and start-up time to the first frame.

Rendering runs offscreen through EGL; on a machine without a GPU that is Mesa llvmpipe (CPU
rendering), whose name is recorded with every figure.  A frame is the whole draw path of
``Viewer.render``: DrawList upload, ground shadow grid, every draw call and the HUD, finished
with ``glFinish`` (physics is measured separately, per step).  Goal (issue 7): >= 30 frames/s
for granular with 32,768 particles, a cradle of 1,000 balls and a 128x128 cloth.

Start-up: ``python -m viewer SCENE --headless --frames 2`` in a subprocess, timed to exit
(frame 0 is the initial state, frame 1 follows the first physics step, so every step kernel has
compiled), once with an empty Numba cache directory (cold) and once again with it filled (warm).
Goals: cold < 60 s, warm < 3 s.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest

from bench._common import QUICK, assert_goal

moderngl = pytest.importorskip("moderngl")

from viewer.app import Viewer  # noqa: E402
from viewer.headless import Offscreen, create_context  # noqa: E402

SIZE = (1280, 720)
GOAL_FPS = 30.0
CASES = {
    "granular": ("N=32768", {"n_particles": 32768, "prefill": True}),
    "cradle": ("balls=1000", {"n_balls": 1000}),
    "cloth": ("128x128", {"nx": 128, "ny": 128, "spacing": 0.025}),
}
QUICK_CASES = {
    "granular": ("N=4096", {"n_particles": 4096, "prefill": True}),
    "cradle": ("balls=100", {"n_balls": 100}),
    "cloth": ("48x48", {"nx": 48, "ny": 48, "spacing": 0.06}),
}
WARM_UP_STEPS = 10 if QUICK else 30  # the 128x128 cloth takes about a second per step


@pytest.fixture(scope="module")
def ctx():
    context = create_context()
    yield context
    context.release()


@pytest.mark.parametrize("scene_name", list(CASES))
def test_frame_time(benchmark, ctx, scene_name):
    size_label, options = (QUICK_CASES if QUICK else CASES)[scene_name]
    viewer = Viewer(ctx, {scene_name: options}, log=lambda text: None)
    started = time.perf_counter()
    viewer.load_scene(scene_name)
    viewer.scene.step(viewer.stepper.dt)
    build_and_first_step = time.perf_counter() - started
    started = time.perf_counter()
    for _ in range(WARM_UP_STEPS):
        viewer.scene.step(viewer.stepper.dt)
    physics_ms = 1e3 * (time.perf_counter() - started) / WARM_UP_STEPS
    viewer.update(viewer.stepper.dt)  # refresh the interpolation snapshots
    offscreen = Offscreen(ctx, SIZE)
    viewer.render(offscreen.framebuffer, SIZE)  # first frame: buffers created, shaders warm

    benchmark.group = "viewer: headless frame 1280x720"
    benchmark.pedantic(viewer.render, args=(offscreen.framebuffer, SIZE), rounds=15 if QUICK else 30,
                       warmup_rounds=2)
    frame_ms = benchmark.stats.stats.mean * 1e3
    fps = 1e3 / frame_ms
    benchmark.extra_info.update({
        "size": f"{scene_name} {size_label}", "renderer": ctx.info["GL_RENDERER"],
        "draw_calls": viewer.renderer.draw_calls, "fps": round(fps, 1),
        "physics_ms_per_step": round(physics_ms, 2),
        "build_and_first_step_s": round(build_and_first_step, 2),
    })
    print(f"\n{scene_name} {size_label}: {frame_ms:.1f} ms/frame ({fps:.0f} fps) on {ctx.info['GL_RENDERER']}, "
          f"{viewer.renderer.draw_calls} draw calls; physics {physics_ms:.1f} ms/step; "
          f"build + first step (compiles on a cold cache) {build_and_first_step:.1f} s")
    assert_goal(fps >= GOAL_FPS, f"{scene_name}: {fps:.1f} frames/s < {GOAL_FPS} on {ctx.info['GL_RENDERER']}")


def _time_to_first_frame(scene_name: str, cache_dir, out_dir) -> float:
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "viewer", scene_name, "--headless", "--frames", "2", "--out",
                    str(out_dir), "--size", "640x360"], check=True, env=environment, capture_output=True)
    return time.perf_counter() - started


@pytest.mark.parametrize("scene_name", list(CASES))
def test_start_up(benchmark, tmp_path, scene_name):
    cache = tmp_path / "numba-cache"

    def empty_cache():
        shutil.rmtree(cache, ignore_errors=True)
        cache.mkdir()

    empty_cache()
    cold = _time_to_first_frame(scene_name, cache, tmp_path / "cold")
    benchmark.group = "viewer: start-up to the first stepped frame (warm Numba cache)"
    benchmark.pedantic(_time_to_first_frame, args=(scene_name, cache, tmp_path / "warm"), rounds=3,
                       warmup_rounds=0)
    warm = benchmark.stats.stats.mean
    benchmark.extra_info.update({"size": scene_name, "cold_start_s": round(cold, 1)})
    print(f"\n{scene_name}: cold start {cold:.1f} s, warm start {warm:.2f} s to the first stepped frame")
    assert_goal(cold < 60.0, f"{scene_name}: cold start {cold:.1f} s >= 60 s")
    assert_goal(warm < 3.0, f"{scene_name}: warm start {warm:.2f} s >= 3 s")
