"""The viewer, offscreen through EGL (Mesa llvmpipe): frames, draw calls, keys, picking, CLI."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

moderngl = pytest.importorskip("moderngl")

from physim.draw import Boxes, DrawList, Spheres  # noqa: E402
from physim.scenes.base import Scene  # noqa: E402
from viewer.app import Viewer  # noqa: E402
from viewer.camera import OrbitCamera  # noqa: E402
from viewer.headless import Offscreen, create_context  # noqa: E402
from viewer.interpolation import interpolate, snapshot  # noqa: E402
from viewer.renderer import SPHERE_COLOR  # noqa: E402

SIZE = (640, 360)


@dataclasses.dataclass
class FallingState:
    positions: np.ndarray
    velocities: np.ndarray


class FallingBalls(Scene):
    """A tiny stand-in scene: balls falling onto y = 0 in a wire box."""

    scene_name = "falling"

    def __init__(self, n_particles: int = 200, emitter_rate: float = 100.0) -> None:
        self.params = {"n_particles": n_particles, "emitter_rate": emitter_rate}
        self.emitter_rate = emitter_rate
        self.model = None
        self._start()

    def _initial_state(self):
        rng = np.random.default_rng(0)
        positions = rng.uniform([-1.0, 1.0, -1.0], [1.0, 3.0, 1.0], (self.params["n_particles"], 3))
        return FallingState(positions, np.zeros_like(positions))

    def _advance(self, dt):
        self.state.velocities[:, 1] -= 9.81 * dt
        self.state.positions += dt * self.state.velocities
        below = self.state.positions[:, 1] < 0.05
        self.state.positions[below, 1] = 0.05
        self.state.velocities[below] = 0.0

    @property
    def positions(self):
        return self.state.positions

    @property
    def velocities(self):
        return self.state.velocities

    def energy(self):
        kinetic = 0.5 * float(np.sum(self.state.velocities ** 2))
        potential = 9.81 * float(np.sum(self.state.positions[:, 1]))
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}

    def draw(self):
        return DrawList(
            spheres=[Spheres(self.state.positions, 0.08)],
            boxes=[Boxes(np.array([[-2.0, 0.0, -2.0]]), np.array([[2.0, 4.0, 2.0]]), wire=True)],
        )


FAKES = {"granular": FallingBalls}  # the cradle and the cloth are physim's own


@pytest.fixture(scope="module")
def ctx():
    context = create_context()
    yield context
    context.release()


@pytest.fixture
def viewer(ctx):
    view = Viewer(ctx, factories=FAKES, log=lambda text: None)
    view.load_scene("granular")
    return view


def _frames(viewer, frames):
    """Render ``frames`` frames one step apart and return the first and the last as arrays."""
    offscreen = Offscreen(viewer.ctx, SIZE)
    images = []
    for frame in range(frames):
        if frame:
            viewer.update(viewer.stepper.dt)
        viewer.render(offscreen.framebuffer, SIZE, hud=False)
        if frame in (0, frames - 1):
            images.append(np.asarray(offscreen.image(), dtype=np.float64) / 255.0)
    return images


def _colour_fraction(image, colour, tolerance=0.25):
    """Fraction of pixels whose hue matches ``colour`` (RGB normalised to unit brightness)."""
    pixels = image / np.maximum(np.linalg.norm(image, axis=-1, keepdims=True), 1e-6)
    target = np.asarray(colour) / np.linalg.norm(colour)
    return float(np.mean(np.linalg.norm(pixels - target, axis=-1) < tolerance))


def _where_drawn(viewer, kind):
    """Pixels that change when the DrawList's ``kind`` batches are left out, and where the
    camera projects those batches' points (pixel x, y from the top-left)."""
    offscreen = Offscreen(viewer.ctx, SIZE)
    shown = viewer.current
    images = []
    shadow = viewer.renderer.shadow
    grid = shadow.update(shown).copy()  # the same ground shadow in both: only the objects differ
    update, shadow.update = shadow.update, lambda drawlist: grid
    try:
        for drawlist in (shown, dataclasses.replace(shown, **{kind: []})):
            viewer.renderer.render(drawlist, viewer.camera, offscreen.framebuffer, SIZE)
            images.append(np.asarray(offscreen.image(), dtype=np.float64) / 255.0)
    finally:
        shadow.update = update
    mask = np.abs(images[0] - images[1]).max(axis=2) > 0.05
    field = {"spheres": "centers", "meshes": "vertices"}[kind]
    points = np.concatenate([getattr(batch, field) for batch in getattr(shown, kind)])
    clip = np.c_[points, np.ones(len(points))] @ (viewer.camera.projection(SIZE[0] / SIZE[1]) @ viewer.camera.view()).T
    projected = (0.5 * clip[:, :2] / clip[:, 3:] + 0.5) * SIZE
    projected[:, 1] = SIZE[1] - projected[:, 1]
    return mask, projected


def test_cradle_balls_sit_in_the_lower_middle_and_swing(ctx):
    view = Viewer(ctx, log=lambda text: None, frame_size=SIZE)
    view.load_scene("cradle")
    first, last = _frames(view, 61)
    assert first.std() > 0.05
    mask, projected = _where_drawn(view, "spheres")
    rows, columns = np.nonzero(mask)
    assert mask.mean() > 0.003  # five balls of 0.2 m are plainly visible
    # The balls hang at the bottom of the frame, centred left to right.
    assert 0.3 * SIZE[0] < columns.mean() < 0.7 * SIZE[0] and rows.mean() > 0.55 * SIZE[1]
    # ... exactly where the camera projects their centres.
    assert np.all(mask[projected[:, 1].astype(int), projected[:, 0].astype(int)])
    assert np.abs(last - first).mean() > 0.001  # the balls have swung


def test_cloth_colour_covers_the_flag_and_it_flaps(ctx):
    view = Viewer(ctx, log=lambda text: None)
    view.load_scene("cloth")
    first, last = _frames(view, 61)
    mask, projected = _where_drawn(view, "meshes")
    rows, columns = np.nonzero(mask)
    assert mask.mean() > 0.05  # the flag is a large part of the frame
    assert _colour_fraction(last[mask], view.current.meshes[0].color, 0.3) > 0.7  # and it is red
    # Where the flag's vertices project, the flag is drawn.
    assert abs(columns.mean() - projected[:, 0].mean()) < 0.1 * SIZE[0]
    assert abs(rows.mean() - projected[:, 1].mean()) < 0.1 * SIZE[1]
    assert np.abs(last - first).mean() > 0.002  # the wind moved it


def test_ctrl_drag_pulls_a_cloth_vertex_towards_the_cursor(ctx):
    def run(pull):
        view = Viewer(ctx, log=lambda text: None)
        view.load_scene("cloth")
        view.paused = True
        index = int(np.argmax(np.linalg.norm(view.scene.positions - view.scene.positions[0], axis=1)))
        vertex = view.scene.positions[index].copy()  # the corner farthest from the first (pinned) one
        clip = np.append(vertex, 1.0) @ (view.camera.projection(SIZE[0] / SIZE[1]) @ view.camera.view()).T
        x, y = (0.5 * clip[:2] / clip[3] + 0.5) * SIZE
        view.mouse_press(x, y, "left", ctrl=True, size=SIZE)
        assert view.grab is not None
        index = view.grab["index"]
        view.mouse_drag(x, y + 100, 0, 100, "left", SIZE)  # up the screen
        origin, direction = view.grab["ray"]
        goal = origin + view.grab["depth"] * direction
        if not pull:
            view.mouse_release()
        for _ in range(20):
            view.single_step()
        return np.linalg.norm(view.scene.positions[index] - goal)

    assert run(pull=True) < 0.5 * run(pull=False)


def test_granular_particles_fall_from_the_emitter_into_the_box(ctx):
    view = Viewer(ctx, {"granular": {"n_particles": 400, "emitter_rate": 2000.0}}, log=lambda text: None)
    view.load_scene("granular")
    first, last = _frames(view, 61)
    assert first.std() > 0.05
    assert np.abs(last - first).mean() > 0.001  # particles have poured out
    assert len(view.scene.positions) > 100
    mask, projected = _where_drawn(view, "spheres")
    rows, columns = np.nonzero(mask)
    # The particles (and the emitter) show inside the box, which is framed in the middle.
    assert mask.mean() > 0.002
    assert 0.25 * SIZE[0] < columns.mean() < 0.75 * SIZE[0] and 0.2 * SIZE[1] < rows.mean() < 0.8 * SIZE[1]
    inside = (projected[:, 0] >= 0) & (projected[:, 0] < SIZE[0]) & (projected[:, 1] >= 0) & (projected[:, 1] < SIZE[1])
    assert inside.all()
    hits = mask[projected[:, 1].astype(int), projected[:, 0].astype(int)]
    assert hits.mean() > 0.8  # nearly every centre is drawn (a few hide behind the cylinders)


def test_frame_is_not_blank_shows_the_balls_in_the_middle_and_moves(viewer):
    first, last = _frames(viewer, 61)
    assert first.std() > 0.05  # not one flat colour
    height, width = first.shape[:2]
    middle = first[height // 4: 3 * height // 4, width // 4: 3 * width // 4]
    border = first[:, : width // 10]
    assert _colour_fraction(middle, SPHERE_COLOR) > 0.02
    assert _colour_fraction(border, SPHERE_COLOR) < 0.002
    # After a second of falling, the balls lie on the floor: the upper middle has emptied.
    assert np.abs(last - first).mean() > 0.005
    upper = slice(height // 4, height // 2)
    assert _colour_fraction(last[upper, width // 4: 3 * width // 4], SPHERE_COLOR) < \
        0.5 * _colour_fraction(first[upper, width // 4: 3 * width // 4], SPHERE_COLOR)


def test_draw_calls_do_not_depend_on_particle_count(ctx, monkeypatch):
    calls = []
    original = moderngl.VertexArray.render

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(moderngl.VertexArray, "render", counting)
    offscreen = Offscreen(ctx, SIZE)
    counts = []
    for scene_name, options in (("granular", {"n_particles": 10}), ("granular", {"n_particles": 20_000}),
                                ("cradle", {"n_balls": 3}), ("cradle", {"n_balls": 300})):
        view = Viewer(ctx, {scene_name: options}, factories=FAKES, log=lambda text: None)
        view.load_scene(scene_name)
        calls.clear()
        view.render(offscreen.framebuffer, SIZE)
        counts.append(len(calls))
        assert view.renderer.draw_calls == len(calls)
    # ground + one per batch + the HUD panel, whatever the number of particles or balls:
    # granular: spheres, wire box; cradle: balls, frame capsules, string capsules
    assert counts == [4, 4, 5, 5]


class Block(FallingBalls):
    """32 x 16 x 32 touching spheres: a pile whose inner particles no camera can see."""

    def _initial_state(self):
        g = (np.arange(32) - 15.5) * 0.1
        x, y, z = np.meshgrid(g, np.arange(16) * 0.1 + 0.05, g, indexing="ij")
        positions = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
        return FallingState(positions, np.zeros_like(positions))

    def draw(self):
        return DrawList(spheres=[Spheres(self.state.positions, 0.05)])


def test_occlusion_culling_drops_hidden_spheres_without_changing_the_image(ctx, monkeypatch):
    import viewer.renderer

    view = Viewer(ctx, factories={"granular": Block}, log=lambda text: None)
    view.load_scene("granular")
    offscreen = Offscreen(ctx, SIZE)
    view.render(offscreen.framebuffer, SIZE, hud=False)
    culled = np.asarray(offscreen.image(), dtype=np.float64)
    drawn = view.renderer.spheres_drawn
    monkeypatch.setattr(viewer.renderer, "CULL_AT_LEAST", 10 ** 9)
    view.render(offscreen.framebuffer, SIZE, hud=False)
    full = np.asarray(offscreen.image(), dtype=np.float64)
    assert view.renderer.spheres_drawn == 16384
    assert drawn < 0.5 * 16384  # most of the block is inside
    # Only rounding-level differences, nowhere a missing sphere.
    assert np.abs(culled - full).max() <= 2.0


def test_interpolation_blends_by_alpha_and_keeps_new_rows():
    before = DrawList(spheres=[Spheres(np.zeros((2, 3)), 0.1)])
    after = DrawList(spheres=[Spheres(np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 2.0], [5.0, 5.0, 5.0]]), 0.1)])
    shown = interpolate(snapshot(before), snapshot(after), 0.25)
    np.testing.assert_allclose(shown.spheres[0].centers, [[0.25, 0.5, 0.75], [0.5, 0.5, 0.5], [5, 5, 5]])


def test_camera_frame_keeps_every_corner_in_view():
    camera = OrbitCamera(yaw_deg=40.0, pitch_deg=25.0)
    low, high = np.array([-2.0, 0.0, -2.0]), np.array([2.0, 4.0, 2.0])
    camera.frame(low, high, aspect=16 / 9)
    corners = np.array([[x, y, z, 1.0] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])])
    clip = corners @ (camera.projection(16 / 9) @ camera.view()).T
    ndc = clip[:, :3] / clip[:, 3:]
    assert np.all(np.abs(ndc[:, :2]) < 1.0) and np.all(clip[:, 3] > 0)
    assert np.max(np.abs(ndc[:, :2])) > 0.75  # and it is not framed from needlessly far away
    origin, direction = camera.ray(320, 180, 640, 360)  # the centre pixel looks at the target
    np.testing.assert_allclose(origin + camera.distance * direction, camera.target, atol=1e-9)


def test_camera_frame_fits_the_box_into_a_region_just_far_enough_back():
    rng = np.random.default_rng(7)
    for _ in range(200):
        camera = OrbitCamera(yaw_deg=rng.uniform(-180, 180), pitch_deg=rng.uniform(-60, 60),
                             fov_deg=rng.uniform(20, 90))
        low = rng.uniform(-3, 3, 3)
        high = low + rng.uniform(0.1, 5, 3)
        x0, y0 = rng.uniform(-1, 0.3, 2)
        x1, y1 = rng.uniform(x0 + 0.3, 1), rng.uniform(y0 + 0.3, 1)
        aspect = rng.uniform(0.5, 2.5)
        camera.frame(low, high, aspect, region=(x0, y0, x1, y1))
        corners = np.array([[x, y, z, 1.0] for x in (low[0], high[0]) for y in (low[1], high[1])
                            for z in (low[2], high[2])])
        clip = corners @ (camera.projection(aspect) @ camera.view()).T
        ndc = clip[:, :2] / clip[:, 3:]
        assert np.all(clip[:, 3] > 0)
        # Every corner lies in the region shrunk 1.2 times about its centre, and one touches its
        # edge: nearer, a corner would leave it.
        middle, half = np.array([x0 + x1, y0 + y1]) / 2, np.array([x1 - x0, y1 - y0]) / 2.4
        reach = np.max(np.abs(ndc - middle) / half)
        assert reach == pytest.approx(1.0, abs=1e-9)


def test_keys_switch_reset_pause_and_single_step(viewer):
    viewer.update(10 / 60)
    assert viewer.scene.steps == 8  # FixedStepper's cap of 8 steps per frame
    initial = viewer.scene._initial_state().positions
    viewer.key("r")
    assert viewer.scene.steps == 0 and viewer.scene.time == 0.0
    np.testing.assert_array_equal(viewer.scene.positions, initial)
    viewer.key("space")
    viewer.update(1.0)
    assert viewer.paused and viewer.scene.steps == 0
    viewer.key("n")
    assert viewer.scene.steps == 1
    viewer.key("p")
    viewer.update(2 / 60)
    assert not viewer.paused and viewer.scene.steps == 3
    viewer.key("3")
    assert viewer.scene_name == "cloth" and type(viewer.scene).__name__ == "Cloth" and viewer.scene.steps == 0
    wind = viewer.scene.wind
    viewer.key("-")  # weaker wind, same direction
    np.testing.assert_allclose(viewer.scene.wind, 0.8 * wind)
    viewer.key("2")
    assert viewer.scene_name == "cradle" and type(viewer.scene).__name__ == "NewtonsCradle"
    viewer.key("+")  # one more lifted ball: the cradle is rebuilt with lifted=2
    assert viewer.scene.params["lifted"] == 2 and viewer.scene.steps == 0
    assert np.count_nonzero(viewer.scene.angles) == 2
    viewer.key("1")
    assert viewer.scene_name == "granular" and type(viewer.scene) is FallingBalls
    viewer.key("+")
    assert viewer.scene.emitter_rate == 150.0
    viewer.key("h")
    assert viewer.show_help


def test_ctrl_drag_picks_the_ball_under_the_cursor_and_pulls_it(viewer):
    viewer.paused = True
    size = SIZE
    nearest = int(np.argmin(np.linalg.norm(viewer.scene.positions - viewer.camera.eye, axis=1)))
    target = viewer.scene.positions[nearest].copy()
    clip = np.append(target, 1.0) @ (viewer.camera.projection(size[0] / size[1]) @ viewer.camera.view()).T
    x, y = (0.5 * clip[:2] / clip[3] + 0.5) * size
    viewer.mouse_press(x, y, "left", ctrl=True, size=size)
    assert viewer.grab is not None and viewer.grab["index"] == nearest
    viewer.mouse_drag(x + 60, y, 60, 0, "left", size)  # pull towards the screen's right
    origin, direction = viewer.grab["ray"]
    goal = origin + viewer.grab["depth"] * direction
    start = np.linalg.norm(viewer.scene.positions[nearest] - goal)
    for _ in range(30):
        viewer.single_step()
    # The spring beats gravity: the ball ends far closer to the cursor ray's point.
    assert np.linalg.norm(viewer.scene.positions[nearest] - goal) < 0.3 * start
    viewer.mouse_release()
    assert viewer.grab is None


def test_ctrl_drag_swings_a_cradle_ball_towards_the_cursor(ctx):
    view = Viewer(ctx, {"cradle": {"lifted": 0}}, log=lambda text: None)
    view.load_scene("cradle")
    view.paused = True
    ball = view.scene.positions[2].copy()  # the middle ball, at rest
    clip = np.append(ball, 1.0) @ (view.camera.projection(SIZE[0] / SIZE[1]) @ view.camera.view()).T
    x, y = (0.5 * clip[:2] / clip[3] + 0.5) * SIZE
    view.mouse_press(x, y, "left", ctrl=True, size=SIZE)
    assert view.grab["index"] == 2
    right = view.camera.view()[0, :3]
    view.mouse_drag(x + 80, y, 80, 0, "left", SIZE)  # drag to the right on screen
    for _ in range(10):
        view.single_step()
    # The pendulum state itself moved: the ball swung the way the cursor went.
    assert abs(view.scene.angles[2]) > 1e-3
    assert (view.scene.positions[2] - ball) @ right > 0.0


def _run(arguments, **env):
    environment = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    environment.update(env)
    return subprocess.run([sys.executable, *arguments], capture_output=True, text=True, env=environment,
                          timeout=120)


def test_without_display_or_headless_the_viewer_fails_fast_and_says_how():
    result = _run(["-m", "viewer", "cloth"])
    assert result.returncode == 2
    assert "no display" in result.stderr and "--headless" in result.stderr


def test_physim_imports_no_viewer_or_gl_library():
    code = ("import sys, physim, physim.scenes, physim.draw, physim.stepper, physim.checkpoint\n"
            "bad = [m for m in ('viewer', 'moderngl', 'pyglet') if m in sys.modules]\n"
            "assert not bad, bad\n")
    result = _run(["-c", code])
    assert result.returncode == 0, result.stderr
