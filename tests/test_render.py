"""Rendering from Python (viewer.render, save_animation, Animation), the HUD's truth and
place, and the headless command line's files; offscreen through EGL (Mesa llvmpipe)."""

from __future__ import annotations

import base64
import dataclasses
import io
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("moderngl")

import physim  # noqa: E402
import viewer  # noqa: E402
from physim.draw import Boxes, DrawList, Spheres  # noqa: E402
from physim.errors import ConfigError  # noqa: E402
from PIL import Image  # noqa: E402
from viewer import offline  # noqa: E402
from viewer.renderer import SPHERE_COLOR  # noqa: E402

from _threads import output_with_threads  # noqa: E402

SMALL = (320, 180)
DT = 1.0 / 60.0


class Ball:
    """Not a physim Scene: just the protocol render() uses (step, draw, time, steps)."""

    def __init__(self) -> None:
        self.position, self.velocity, self.time, self.steps = np.array([[0.0, 1.0, 0.0]]), 0.0, 0.0, 0

    def step(self, dt: float) -> None:
        self.velocity -= 9.81 * dt
        self.position[0, 1] += self.velocity * dt
        self.time, self.steps = self.time + dt, self.steps + 1

    def draw(self) -> DrawList:
        return DrawList(spheres=[Spheres(self.position, 0.3)])


class Empty(Ball):
    """Draws nothing: a frame of it is the background (sky and ground) alone."""

    def draw(self) -> DrawList:
        return DrawList()


def _camera_used() -> viewer.Camera:
    """The camera of the last render (auto-framed or given), as an explicit Camera."""
    camera = offline._renderer().viewer.camera
    return viewer.Camera(tuple(camera.target), camera.distance, camera.yaw_deg, camera.pitch_deg, camera.fov_deg)


def test_render_gives_rgb_frames_of_the_size_asked_and_steps_the_scene_in_place():
    scene = physim.scenes.NewtonsCradle()
    frames = viewer.render(scene, frames=4, size=SMALL)
    assert len(frames) == 4
    assert all(frame.shape == (180, 320, 3) and frame.dtype == np.uint8 for frame in frames)
    assert scene.steps == 3 and scene.time == pytest.approx(3 * DT)
    context = offline._renderer().ctx
    viewer.render(scene, size=(160, 90))
    assert offline._renderer().ctx is context  # one EGL context for every call


class Boxed:
    """A cradle inside a fixed wire box: the ground, sized from the first frame's bounds, is
    then the same whichever state is shown first."""

    def __init__(self) -> None:
        self.cradle = physim.scenes.NewtonsCradle()
        self.step = self.cradle.step

    def draw(self) -> DrawList:
        drawn = self.cradle.draw()
        return dataclasses.replace(drawn, boxes=[*drawn.boxes, Boxes(np.array([[-6.0, 0.0, -6.0]]),
                                                                     np.array([[6.0, 6.0, 6.0]]), wire=True)])


def test_frame_k_is_the_scene_after_k_steps_and_frame_0_the_initial_state():
    frames = viewer.render(physim.scenes.NewtonsCradle(), frames=3, size=SMALL)
    np.testing.assert_array_equal(frames[0], viewer.render(physim.scenes.NewtonsCradle(), size=SMALL)[0])
    camera = {"target": (0.0, 2.0, 0.0), "distance": 9.0}
    stepped = Boxed()
    for _ in range(5):
        stepped.step(DT)
    again = viewer.render(Boxed(), frames=6, size=SMALL, camera=camera)
    np.testing.assert_array_equal(again[5], viewer.render(stepped, size=SMALL, camera=camera)[0])
    assert np.any(again[5] != again[0])


def test_the_cradle_frames_move_they_are_not_one_repeated_image():
    frames = viewer.render(physim.scenes.NewtonsCradle(), frames=30, size=SMALL)
    changed = [np.count_nonzero(np.any(a != b, axis=2)) for a, b in zip(frames, frames[1:])]
    assert min(changed) > 0  # every frame differs from the one before
    # and the lifted ball, falling faster and faster, has moved well away from its start
    assert np.count_nonzero(np.any(frames[29] != frames[0], axis=2)) > 0.005 * SMALL[0] * SMALL[1]


def test_any_object_with_step_and_draw_renders():
    ball = Ball()
    frames = viewer.render(ball, frames=31, size=SMALL, camera={"target": (0.0, 0.0, 0.0), "distance": 8.0})
    first, last = frames[0], frames[-1]
    assert ball.steps == 30

    def blue_rows(frame):
        pixels = frame / np.maximum(np.linalg.norm(frame, axis=2, keepdims=True), 1e-6)
        blue = np.linalg.norm(pixels - np.asarray(SPHERE_COLOR) / np.linalg.norm(SPHERE_COLOR), axis=2) < 0.25
        return np.nonzero(blue)[0]

    # The ball is drawn, and after half a second of falling (1.1 m) it is lower in the frame.
    assert blue_rows(first).size > 100 and blue_rows(last).mean() > blue_rows(first).mean() + 10


@pytest.mark.parametrize("camera, named", [
    ({"distance": -1.0}, "camera distance"),
    ({"pitch_deg": 95.0}, "camera pitch_deg"),
    ({"fov_deg": 0.0}, "camera fov_deg"),
    ({"target": (0.0, 1.0)}, "camera target"),
    ({"target": (0.0, float("nan"), 0.0)}, "camera target"),
    ({"zoom": 2.0}, "camera: unknown key 'zoom'"),
    ("front", "camera must be None, a viewer.Camera or a dict"),
])
def test_a_bad_camera_is_a_config_error_naming_it(camera, named):
    scene = physim.scenes.NewtonsCradle()
    with pytest.raises(ConfigError, match=named):
        viewer.render(scene, camera=camera, size=SMALL)
    assert scene.steps == 0


@pytest.mark.parametrize("arguments, named", [
    ({"frames": 0}, "frames"), ({"size": (8, 100)}, "size width"), ({"size": 640}, "size"),
    ({"dt": 0.0}, "dt"), ({"hud": "yes"}, "hud"),
])
def test_bad_render_arguments_are_config_errors_naming_them(arguments, named):
    with pytest.raises(ConfigError, match=named):
        viewer.render(physim.scenes.NewtonsCradle(), **{"size": SMALL, **arguments})


def test_a_bad_fps_is_refused_before_rendering():
    scene = physim.scenes.NewtonsCradle()
    for fps in (0.0, 120.0, float("inf")):  # a GIF cannot hold delays under a centisecond
        with pytest.raises(ConfigError, match="fps"):
            viewer.save_animation("clip.gif", scene, frames=2, size=SMALL, fps=fps)
    assert scene.steps == 0


def test_what_is_not_a_scene_is_a_config_error():
    with pytest.raises(ConfigError, match="scene must be a physim scene"):
        viewer.render(object())
    with pytest.raises(ConfigError, match="scene_or_frames must be"):
        viewer.save_animation("clip.gif", 3)


def _record_overlays(monkeypatch, what):
    """A list that receives ``what(renderer)`` each time a renderer draws a text panel."""
    seen = []
    renderer_class = type(offline._renderer().viewer.renderer)
    draw_overlay = renderer_class.draw_overlay

    def recording(self, texture, rectangle):
        seen.append(what(self))
        return draw_overlay(self, texture, rectangle)

    monkeypatch.setattr(renderer_class, "draw_overlay", recording)
    return seen


def test_the_hud_of_frame_k_shows_the_time_and_step_of_frame_k(monkeypatch):
    texts = _record_overlays(monkeypatch, lambda renderer: offline._renderer().viewer.hud.text)
    viewer.render(physim.scenes.NewtonsCradle(), frames=6, size=SMALL, hud=True)
    assert [text.split("\n")[0] for text in texts] == [
        f"cradle   t = {k * DT:.2f} s   step {k}" for k in range(6)]


def test_a_window_frame_between_two_steps_shows_the_clock_of_the_state_it_blends(monkeypatch):
    from viewer.app import Viewer

    view = Viewer(offline._renderer().ctx, log=lambda text: None)
    texts = _record_overlays(monkeypatch, lambda renderer: view.hud.text)
    view.load_scene("cradle")
    framebuffer = offline._renderer().framebuffer(SMALL).framebuffer
    view.update(DT)  # one step is taken, and the frame still shows the state before it (alpha 0)
    assert view.scene.steps == 1 and view.alpha == pytest.approx(0.0, abs=1e-9)
    view.render(framebuffer, SMALL)
    view.update(0.75 * DT)  # no new step: three quarters of the way from step 0 to step 1
    view.render(framebuffer, SMALL)
    assert texts[0].startswith("cradle   t = 0.00 s   step 0\n")
    assert texts[1].startswith(f"cradle   t = {0.75 * DT:.2f} s   step 1\n")


@pytest.mark.slow
@pytest.mark.parametrize("scene_class", [physim.scenes.Cloth, physim.scenes.NewtonsCradle])
def test_the_hud_covers_no_pixel_of_the_scene(scene_class, monkeypatch):
    boxes = _record_overlays(monkeypatch, lambda renderer: offline._renderer().viewer.hud.box(renderer._size,
                                                                                              "top-left"))
    size = offline.DEFAULT_SIZE
    with_hud = viewer.render(scene_class(), frames=120, size=size, hud=True)
    camera = _camera_used()
    without = viewer.render(scene_class(), frames=120, size=size, camera=camera)
    background = viewer.render(Empty(), size=size, camera=camera)[0]
    assert len(boxes) == 120
    for frame, (hud, plain, (left, top, right, bottom)) in enumerate(zip(with_hud, without, boxes)):
        scene_pixels = np.any(plain != background, axis=2)
        assert scene_pixels.mean() > 0.02
        assert not scene_pixels[top:bottom, left:right].any(), f"frame {frame}: the HUD covers the scene"
        panel = np.any(hud != plain, axis=2)
        assert panel[top:bottom, left:right].mean() > 0.9  # the panel is drawn there ...
        panel[top:bottom, left:right] = False
        assert not panel.any()  # ... and nowhere else


def _decoded(data: bytes) -> tuple[list[np.ndarray], list[float], Image.Image]:
    image = Image.open(io.BytesIO(data))
    frames, durations = [], []
    for number in range(image.n_frames):
        image.seek(number)
        frames.append(np.asarray(image.convert("RGB")).astype(np.int16))
        durations.append(image.info["duration"])
    return frames, durations, image


@pytest.mark.slow
@pytest.mark.parametrize("scene_class", [physim.scenes.Granular, physim.scenes.NewtonsCradle, physim.scenes.Cloth])
def test_the_default_two_second_gif_lasts_two_seconds_loops_and_is_under_3_mb(scene_class, tmp_path):
    frames = viewer.render(scene_class(), frames=120, hud=True)  # the command line's default clip
    path = viewer.save_animation(tmp_path / "clip.gif", frames)
    data = path.read_bytes()
    assert len(data) < 3_000_000
    decoded, durations, image = _decoded(data)
    assert image.info["loop"] == 0
    assert abs(sum(durations) / 1000.0 - 120 / 60) <= 0.010
    # Each shown frame is the rendered one, up to the palette: nothing stale or transparent shows.
    assert len(decoded) == 120
    for shown, rendered in zip(decoded, frames):
        assert np.abs(shown - rendered).mean() < 3.0


@pytest.mark.parametrize("frames", [1, 2, 3, 7, 59, 61, 125])
def test_gif_and_png_delays_add_up_to_the_clip_length_after_every_frame(frames):
    from viewer.record import delays

    for ticks_per_second, tick in ((100, 0.01), (1000, 0.001)):
        steps = delays(frames, 60.0, ticks_per_second)
        assert len(steps) == frames and min(steps) >= 1
        elapsed = np.cumsum(steps) * tick
        assert np.all(np.abs(elapsed - np.arange(1, frames + 1) / 60.0) <= tick / 2 + 1e-12)


def test_an_animation_shows_in_a_notebook_as_an_animated_png_at_its_speed():
    animation = viewer.animate(physim.scenes.NewtonsCradle(), frames=30, size=SMALL)
    html = animation._repr_html_()
    assert html.startswith('<img src="data:image/png;base64,') and 'width="320" height="180"' in html
    data = base64.b64decode(html.split("base64,")[1].split('"')[0])
    decoded, durations, image = _decoded(data)
    assert image.format == "PNG" and len(decoded) == 30
    assert abs(sum(durations) - 500.0) <= 0.5  # 30 frames at 60 fps, in milliseconds
    assert max(np.abs(shown - rendered).mean() for shown, rendered in zip(decoded, animation.frames)) < 3.0
    assert animation._repr_png_() is None  # several frames: the HTML shows them

    still = viewer.animate(physim.scenes.NewtonsCradle(), frames=1, size=SMALL)
    png = Image.open(io.BytesIO(still._repr_png_()))
    np.testing.assert_array_equal(np.asarray(png.convert("RGB")), still.frames[0])  # lossless


def test_mp4_without_imageio_ffmpeg_is_a_config_error_saying_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if not installed
    scene = physim.scenes.NewtonsCradle()
    with pytest.raises(ConfigError, match="pip install imageio-ffmpeg"):
        viewer.save_animation(tmp_path / "clip.mp4", scene, frames=3, size=SMALL)
    assert scene.steps == 0 and not list(tmp_path.iterdir())  # refused before anything is done


def test_mp4_with_imageio_ffmpeg_holds_every_frame_at_60_fps(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    frames = viewer.render(physim.scenes.NewtonsCradle(), frames=30, size=SMALL)
    path = viewer.save_animation(tmp_path / "clip.mp4", frames)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert meta["fps"] == 60.0 and meta["size"] == SMALL
    decoded = [np.frombuffer(data, np.uint8).reshape(180, 320, 3).astype(np.int16) for data in reader]
    assert len(decoded) == 30
    assert max(np.abs(shown - rendered).mean() for shown, rendered in zip(decoded, frames)) < 4.0  # lossy H.264
    with pytest.raises(ConfigError, match="even width and height"):
        viewer.save_animation(tmp_path / "odd.mp4", [frame[:179] for frame in frames])


def _run_viewer(arguments, cwd, code=None):
    environment = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    command = [sys.executable, "-c", code, *arguments] if code else [sys.executable, "-m", "viewer", *arguments]
    return subprocess.run(command, capture_output=True, text=True, env=environment, cwd=cwd, timeout=300)


def test_the_command_line_writes_pngs_only_into_out_and_the_animation_only_where_asked(tmp_path):
    result = _run_viewer(["cradle", "--headless", "--frames", "5", "--size", "160x90", "--record", "clip.gif"],
                         tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["clip.gif"]  # no PNGs, no out/
    with Image.open(tmp_path / "clip.gif") as gif:
        assert gif.n_frames == 5 and gif.size == (160, 90)
    result = _run_viewer(["cradle", "--headless", "--frames", "3", "--size", "160x90", "--out", "frames"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"cradle_{k:04d}.png" for k in range(3)]
    result = _run_viewer(["cradle", "--headless"], tmp_path)  # nothing asked: nothing written
    assert result.returncode == 2 and "--out" in result.stderr and "--record" in result.stderr


def test_the_command_line_says_what_to_install_for_mp4_without_a_traceback(tmp_path):
    code = ("import sys; sys.modules['imageio_ffmpeg'] = None\n"
            "from viewer.__main__ import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    result = _run_viewer(["cradle", "--headless", "--record", "clip.mp4"], tmp_path, code=code)
    assert result.returncode == 2
    assert "pip install imageio-ffmpeg" in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())


def test_one_and_two_threads_render_the_same_pixels():
    script = ("import hashlib, physim, viewer\n"
              "for scene in (physim.scenes.NewtonsCradle(), physim.scenes.Cloth()):\n"
              "    for frame in viewer.render(scene, frames=30, size=(320, 180), hud=True):\n"
              "        print(hashlib.sha256(frame.tobytes()).hexdigest())\n")
    # Numba's threads (the physics) and llvmpipe's (the rasteriser) both.
    one = output_with_threads(script, 1, LP_NUM_THREADS="1")
    two = output_with_threads(script, 2, LP_NUM_THREADS="2")
    assert len(one.split()) == 60 and one == two
