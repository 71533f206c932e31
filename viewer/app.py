"""The viewer's behaviour, independent of any window: scenes, fixed-step physics, input, HUD.

A :class:`Viewer` owns a scene, a :class:`physim.FixedStepper` (60 Hz), an orbit camera and a
:class:`~viewer.renderer.Renderer`.  Front ends feed it wall-clock time (:meth:`Viewer.update`),
named keys (:meth:`Viewer.key`) and mouse events, and ask it to draw into a framebuffer
(:meth:`Viewer.render`).  The pyglet window (``viewer.window``) and the headless EGL runner
(``viewer.headless``) are both thin wrappers, so tests drive exactly what a user drives.

Picking (Ctrl + left drag) pulls the item under the cursor towards the point on the cursor ray
at the depth where it was grabbed, with a critically damped spring applied before every physics
step through the scene's state arrays (:func:`pull_item`).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import moderngl
import numpy as np
from PIL import Image

from physim import FixedStepper
from physim.errors import ConfigError, SimulationDiverged

from .camera import OrbitCamera
from .hud import MARGIN, TextPanel
from .interpolation import interpolate, snapshot
from .renderer import Renderer

SCENE_KEYS = {"1": "granular", "2": "cradle", "3": "cloth"}
COMPILE_NOTICE = ("Building the scene. The first run of a scene compiles physim's Numba kernels (about a "
                  "minute for granular, 20 s for cloth, 6 s for the cradle on 2 cores); later runs load them "
                  "from the cache in about a second.")
PICK_OMEGA = 12.0  # rad/s: the picking spring's natural frequency

HELP = "\n".join("\t".join(row) for row in (
    ("Controls", ""),
    ("left drag", "orbit"),
    ("right drag", "pan"),
    ("scroll", "zoom"),
    ("F", "frame the scene"),
    ("Ctrl + left drag", "grab and pull a particle, ball or cloth vertex"),
    ("1 / 2 / 3", "granular / cradle / cloth"),
    ("R", "reset the scene"),
    ("Space or P", "pause / resume"),
    ("N or .", "single step (while paused)"),
    ("+ / -", "change the scene's main parameter"),
    ("S", "screenshot (PNG)"),
    ("H", "this help"),
    ("Esc", "quit"),
))


# --- the main parameter of each scene (the +/- keys) ------------------------------------------
@dataclass(frozen=True)
class MainParameter:
    """How +/- changes a scene: ``change(scene, direction) -> scene`` (the same or a rebuilt one)."""

    label: str
    describe: Callable[[object], str]
    change: Callable[[object, int], object]


def _change_emitter_rate(scene, direction: int):
    rate = float(scene.emitter_rate)
    scene.emitter_rate = rate * 1.5 if direction > 0 and rate > 0 else (100.0 if direction > 0 else rate / 1.5)
    return scene


def _change_lifted(scene, direction: int):
    return type(scene)(**{**scene.params, "lifted": int(scene.params["lifted"]) + direction})


def _change_wind(scene, direction: int):
    wind = np.asarray(scene.wind, dtype=np.float64)
    if not np.any(wind) and direction > 0:
        wind = np.array([1.0, 0.0, 0.0])
    scene.wind = wind * (1.25 if direction > 0 else 0.8)
    return scene


PARAMETERS = {
    "granular": MainParameter("emitter rate", lambda s: f"{float(s.emitter_rate):.0f} particles/s",
                              _change_emitter_rate),
    "cradle": MainParameter("lifted balls", lambda s: str(s.params["lifted"]), _change_lifted),
    "cloth": MainParameter("wind", lambda s: f"{float(np.linalg.norm(s.wind)):.2f} m/s", _change_wind),
}


def pull_item(scene, index: int, target: np.ndarray, dt: float) -> None:
    """Pull item ``index`` towards ``target`` (3,) m for one step of ``dt`` s, in its state arrays.

    A critically damped spring of natural frequency ``PICK_OMEGA``, written for how each scene
    stores its state:

    * particles (granular, cloth: ``positions``/``velocities`` are views of the state): the
      position closes the fraction ``1 - exp(-omega dt)`` of the gap and the velocity is damped
      by ``exp(-omega dt)``.  Moving the position, not only the velocity, is what lets a single
      cloth vertex drag its inextensible neighbours; the position-based solvers then spread it.
    * the cradle (state: pendulum angles; ``velocities`` are recomputed): the spring
      acceleration ``omega^2 (target - x) - 2 omega v`` is projected on the swing direction
      t = (cos theta, sin theta, 0): ``angular_velocity += dt (a . t) / L``.
    """
    position, velocity = scene.positions[index], scene.velocities[index]
    if hasattr(scene, "angular_velocities"):
        theta = float(scene.angles[index])
        tangent = np.array([np.cos(theta), np.sin(theta), 0.0])
        pull = PICK_OMEGA ** 2 * (target - position) - 2.0 * PICK_OMEGA * velocity
        scene.angular_velocities[index] += dt * float(pull @ tangent) / scene.model.length
    else:
        decay = np.exp(-PICK_OMEGA * dt)
        scene.positions[index] = position + (1.0 - decay) * (target - position)
        scene.velocities[index] = decay * velocity


def default_factory(name: str) -> Callable[..., object]:
    """The physim scene class for ``name`` (imported on first use)."""
    import physim.scenes

    return physim.scenes.get(name)


def read_pixels(framebuffer: moderngl.Framebuffer, size: tuple[int, int]) -> np.ndarray:
    """The RGB pixels of ``framebuffer`` (``size`` = (width, height)) as a (height, width, 3)
    uint8 array, top row first."""
    width, height = size
    data = framebuffer.read(viewport=(0, 0, width, height), components=3)
    return np.frombuffer(data, dtype=np.uint8).reshape(height, width, 3)[::-1].copy()


def read_image(framebuffer: moderngl.Framebuffer, size: tuple[int, int]) -> Image.Image:
    """The RGB pixels of ``framebuffer`` as a Pillow image (top row first)."""
    return Image.fromarray(read_pixels(framebuffer, size))


class Viewer:
    """Scene, physics clock, camera, input handling and drawing of one view.

    Parameters
    ----------
    ctx : moderngl.Context
    scene_options : dict
        Per scene name, keyword arguments for its constructor (e.g. ``{"granular":
        {"n_particles": 32768}}``).
    factories : dict, optional
        Scene name -> constructor; default the physim scenes (tests pass small fakes).
    log : callable
        Where start-up messages go (default: print to stderr).
    interactive : bool
        A window's HUD (FPS, timings, the parameter and help lines); False for offline frames,
        whose HUD holds only the drawn state (scene, time, step, what is drawn), so that the
        same run gives the same pixels on any machine.
    frame_size : (width, height), pixels
        The size frames will have, for framing scenes before the first frame is drawn (after
        it, the last frame's size).
    """

    def __init__(self, ctx: moderngl.Context, scene_options: dict | None = None,
                 factories: dict | None = None, log: Callable[[str], None] | None = None,
                 interactive: bool = True, frame_size: tuple[int, int] = (1280, 720)) -> None:
        self.ctx = ctx
        self.renderer = Renderer(ctx)
        self.hud, self.help_panel, self.message_panel = TextPanel(ctx), TextPanel(ctx), TextPanel(ctx)
        self.scene_options = scene_options or {}
        self.factories = factories or {}
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.camera = OrbitCamera()
        self.stepper = FixedStepper(1.0 / 60.0)
        self.scene = None
        self.scene_name = ""
        self.interactive = interactive
        #: Whether framing leaves the HUD's corner free (off for frames drawn without a HUD).
        self.reserve_hud = True
        self.paused = False
        self.show_help = False
        self.status = ""
        self.grab: dict | None = None
        self.frame_seconds = 1.0 / 60.0
        self.physics_ms = 0.0
        self.render_ms = 0.0
        self.alpha = 0.0
        self.frame_size = frame_size
        self._figures = ""  # the HUD's timing line, refreshed 4 times a second
        self._figures_refreshed = -1.0
        self.screenshot_requested = False
        #: Reads a drawn frame as an image; the window replaces it (see viewer.window).
        self.frame_reader: Callable[[moderngl.Framebuffer, tuple[int, int]], Image.Image] = read_image
        self.last_frame: tuple[moderngl.Framebuffer, tuple[int, int]] | None = None

    # --- scenes ---------------------------------------------------------------------------
    def load_scene(self, name: str) -> None:
        """Build scene ``name`` ('granular', 'cradle', 'cloth') and frame it."""
        factory = self.factories.get(name) or default_factory(name)
        self.log(f"viewer: {name}: {COMPILE_NOTICE}")
        started = time.perf_counter()
        self._use_scene(name, factory(**self.scene_options.get(name, {})))
        self.frame_scene()
        self.log(f"viewer: {name} ready in {time.perf_counter() - started:.1f} s")

    def show(self, scene, name: str) -> None:
        """Show ``scene`` (any object with ``step(dt)`` and ``draw()``; its ``time`` and ``steps``,
        if it has them, go in the HUD) under ``name`` and frame it."""
        self._use_scene(name, scene)
        self.frame_scene()

    def _use_scene(self, name: str, scene) -> None:
        self.scene, self.scene_name = scene, name
        self.current = snapshot(scene.draw())
        self.previous = self.current
        self.clock = self.previous_clock = self._scene_clock()
        self.renderer.clear_batches()
        self.renderer.place_ground(self.current)
        self.stepper.reset()
        self.grab = None
        self.alpha = 0.0

    def reset(self) -> None:
        """Return the scene to its initial state."""
        self.scene.reset()
        self._use_scene(self.scene_name, self.scene)
        self.status = "reset"

    def frame_scene(self) -> None:
        """Point the camera at everything the scene draws, except floor slabs (solid boxes
        less than 5 % as tall as they are wide), which would make the scene itself small."""
        slabs_left_out = []
        for batch in self.current.boxes:
            size = np.asarray(batch.max) - np.asarray(batch.min)
            flat = (~np.asarray(batch.wire)) & (size[:, 1] < 0.05 * np.maximum(size[:, 0], size[:, 2]))
            if not np.all(flat):
                slabs_left_out.append(dataclasses.replace(batch, min=batch.min[~flat], max=batch.max[~flat]))
        shown = dataclasses.replace(self.current, boxes=slabs_left_out)
        low, high = shown.bounds()
        width, height = self.frame_size
        regions = self.free_regions() if self.reserve_hud else []
        distances = []
        for region in regions:
            self.camera.frame(low, high, aspect=width / height, region=region)
            distances.append(self.camera.distance)
        # Of the frame's parts beside and below the HUD, the one that shows the scene largest.
        best = regions[int(np.argmin(distances))] if regions else (-1.0, -1.0, 1.0, 1.0)
        self.camera.frame(low, high, aspect=width / height, region=best)

    def free_regions(self) -> list[tuple[float, float, float, float]]:
        """The parts of the frame (NDC rectangles x0, y0, x1, y1) clear of the top-left HUD:
        right of it and below it, each kept if it is at least a third of the frame.

        The HUD's width is reserved with room for three more digits than its present text,
        as its figures grow (steps, particle counts)."""
        self.hud.set_text(self.hud_text())
        width, height = self.frame_size
        panel_width = self.hud.size[0] + 3 * self.hud.font.getlength("8")
        clear_x = 2.0 * (2 * MARGIN + panel_width) / width - 1.0
        clear_y = 1.0 - 2.0 * (2 * MARGIN + self.hud.size[1]) / height
        regions = []
        if clear_x < 1.0 / 3.0:
            regions.append((clear_x, -1.0, 1.0, 1.0))
        if clear_y > -1.0 / 3.0:
            regions.append((-1.0, -1.0, 1.0, clear_y))
        return regions

    def change_parameter(self, direction: int) -> None:
        """+1 / -1: change the scene's main parameter (see :data:`PARAMETERS`)."""
        parameter = PARAMETERS.get(self.scene_name)
        if parameter is None:
            return
        try:
            scene = parameter.change(self.scene, direction)
        except ConfigError as error:
            self.status = str(error)
            return
        if scene is not self.scene:
            self._use_scene(self.scene_name, scene)
        self.status = f"{parameter.label}: {parameter.describe(self.scene)}"

    # --- physics clock ----------------------------------------------------------------------
    def _step(self, dt: float) -> None:
        self._pull_grabbed(dt)
        started = time.perf_counter()
        self.scene.step(dt)
        self.physics_ms = 1e3 * (time.perf_counter() - started)
        self.previous, self.previous_clock = self.current, self.clock
        self.current, self.clock = snapshot(self.scene.draw()), self._scene_clock()

    def _scene_clock(self) -> tuple[float, int] | None:
        """The scene's (time s, steps), or None for an object that does not count them."""
        seconds, steps = getattr(self.scene, "time", None), getattr(self.scene, "steps", None)
        return None if seconds is None or steps is None else (float(seconds), int(steps))

    def step(self, dt: float) -> None:
        """One physics step of ``dt`` s, shown whole in the next frame (offline rendering:
        a :class:`~physim.errors.SimulationDiverged` propagates)."""
        self._step(dt)
        self.alpha = 1.0

    def drawn_clock(self) -> tuple[float, int] | None:
        """Simulated time (s) and step of the state the next frame draws (None if the scene
        does not count them).

        Between two physics steps the frame blends them by ``alpha``: the time is blended the
        same way and the step is the nearer of the two."""
        if self.paused or self.alpha >= 1.0 or self.clock is None or self.previous_clock is None:
            return self.clock
        (before, steps_before), (after, steps_after) = self.previous_clock, self.clock
        return before + self.alpha * (after - before), steps_after if self.alpha >= 0.5 else steps_before

    def update(self, elapsed_seconds: float) -> None:
        """Advance physics by ``elapsed_seconds`` of wall-clock time (whole 1/60 s steps)."""
        if elapsed_seconds > 0:
            self.frame_seconds += 0.1 * (elapsed_seconds - self.frame_seconds)
        if self.paused or self.scene is None:
            return
        try:
            self.alpha = self.stepper.advance(elapsed_seconds, self._step)
        except SimulationDiverged as error:
            self.paused = True
            self.status = f"paused: {error}"

    def single_step(self) -> None:
        """One physics step (used while paused)."""
        try:
            self._step(self.stepper.dt)
        except SimulationDiverged as error:
            self.status = f"paused: {error}"
        self.alpha = 1.0

    # --- input ------------------------------------------------------------------------------
    def key(self, name: str) -> None:
        """Handle a key by name: '1'..'3', 'r', 'space', 'p', 'n', '.', 'h', '+', '-', 's', 'f'."""
        if name in SCENE_KEYS:
            self.load_scene(SCENE_KEYS[name])
        elif name == "r":
            self.reset()
        elif name in ("space", "p"):
            self.paused = not self.paused
            self.status = "paused" if self.paused else ""
            self.alpha = 1.0 if self.paused else self.alpha
        elif name in ("n", ".") and self.paused:
            self.single_step()
        elif name == "h":
            self.show_help = not self.show_help
        elif name in ("+", "-"):
            self.change_parameter(+1 if name == "+" else -1)
        elif name == "s":
            self.screenshot_requested = True  # taken right after the next frame is drawn
        elif name == "f":
            self.frame_scene()

    def mouse_press(self, x: float, y: float, button: str, ctrl: bool, size: tuple[int, int]) -> None:
        """A button went down at window pixel (x, y) (origin bottom-left)."""
        if button == "left" and ctrl:
            self.grab = self._pick(x, y, size)

    def mouse_drag(self, x: float, y: float, dx: float, dy: float, button: str, size: tuple[int, int]) -> None:
        """The cursor moved by (dx, dy) pixels with ``button`` held."""
        if self.grab is not None and button == "left":
            self.grab["ray"] = self.camera.ray(x, y, *size)
        elif button == "left":
            self.camera.orbit(dx, dy)
        elif button == "right":
            self.camera.pan(dx, dy, size[1])

    def mouse_release(self) -> None:
        self.grab = None

    def scroll(self, clicks: float) -> None:
        self.camera.zoom(clicks)

    def _pick(self, x: float, y: float, size: tuple[int, int]) -> dict | None:
        """The scene row nearest the cursor ray within a pick radius, with its depth along the ray."""
        origin, direction = self.camera.ray(x, y, *size)
        positions = np.asarray(self.scene.positions)
        low, high = self.current.bounds()
        radii = [float(np.max(batch.radii)) for batch in self.current.spheres if len(batch.centers)]
        # Spheres are hit where the ray meets them; bare points (cloth vertices) within 3 % of
        # the scene's size.
        tolerance = max(radii) if radii else 0.03 * float(np.linalg.norm(high - low))
        along = (positions - origin) @ direction
        distance = np.linalg.norm(positions - origin - along[:, None] * direction, axis=1)
        hits = np.flatnonzero((distance < tolerance) & (along > 0))
        if hits.size == 0:
            return None
        index = int(hits[np.argmin(along[hits])])
        return {"index": index, "depth": float(along[index]), "ray": (origin, direction)}

    def _pull_grabbed(self, dt: float) -> None:
        if self.grab is None:
            return
        origin, direction = self.grab["ray"]
        pull_item(self.scene, self.grab["index"], origin + self.grab["depth"] * direction, dt)

    # --- drawing ----------------------------------------------------------------------------
    def counts(self) -> str:
        """What is on screen, e.g. 'spheres 2000 | capsules 2 | mesh 400 vertices, 722 triangles'."""
        parts = []
        spheres = sum(len(b.centers) for b in self.current.spheres)
        if spheres:
            parts.append(f"spheres {spheres}")
        capsules = sum(len(b.p0) for b in self.current.capsules)
        if capsules:
            parts.append(f"capsules {capsules}")
        for mesh in self.current.meshes:
            parts.append(f"mesh {len(mesh.vertices)} vertices, {len(mesh.triangles)} triangles")
        pairs = getattr(getattr(self.scene, "model", None), "pairs", None)  # the cloth's distance constraints
        if pairs is not None:
            parts.append(f"constraints {len(pairs)}")
        return " | ".join(parts)

    def hud_text(self) -> str:
        """The HUD's lines for the state the next frame draws (see :meth:`drawn_clock`)."""
        clock = self.drawn_clock()
        state = self.scene_name + ("" if clock is None else f"   t = {clock[0]:.2f} s   step {clock[1]}")
        state += "   PAUSED" if self.paused else ""
        if not self.interactive:
            return "\n".join([state, self.counts()])
        now = time.perf_counter()
        # Timings change every frame: showing them 4 times a second keeps them readable.
        if now - self._figures_refreshed > 0.25 or not self._figures:
            self._figures = (f"FPS {1.0 / max(self.frame_seconds, 1e-6):.0f}   physics {self.physics_ms:.1f} "
                             f"ms/step   render {self.render_ms:.1f} ms   draw calls {self.renderer.draw_calls}")
            self._figures_refreshed = now
        parameter = PARAMETERS.get(self.scene_name)
        lines = [state, self._figures, self.counts()]
        if parameter is not None:
            lines.append(f"{parameter.label} {parameter.describe(self.scene)}  (+/-)")
        lines.append(self.status or "H: help")
        return "\n".join(lines)

    def render(self, framebuffer: moderngl.Framebuffer, size: tuple[int, int], hud: bool = True) -> None:
        """Draw the current frame (positions interpolated by alpha) into ``framebuffer``."""
        started = time.perf_counter()
        self.frame_size = (max(size[0], 1), max(size[1], 1))
        self.renderer.draw_calls = 0
        shown = self.current if self.paused else interpolate(self.previous, self.current, self.alpha)
        self.renderer.render(shown, self.camera, framebuffer, size)
        if hud:
            self.hud.set_text(self.hud_text())  # rasterised only when the text changed
            self.renderer.draw_overlay(self.hud.texture, self.hud.rectangle(size, "top-left"))
            if self.show_help:
                self.help_panel.set_text(HELP)
                self.renderer.draw_overlay(self.help_panel.texture, self.help_panel.rectangle(size, "center"))
        self.ctx.finish()
        self.render_ms = 1e3 * (time.perf_counter() - started)
        self.last_frame = (framebuffer, size)
        if self.screenshot_requested:
            self.screenshot_requested = False
            self.status = f"saved {self.screenshot()}"

    def render_message(self, framebuffer: moderngl.Framebuffer, size: tuple[int, int], text: str) -> None:
        """A plain frame with ``text`` in the middle (the start-up notice)."""
        framebuffer.use()
        framebuffer.clear(0.12, 0.13, 0.16, 1.0)
        self.message_panel.set_text(text)
        self.renderer.draw_overlay(self.message_panel.texture, self.message_panel.rectangle(size, "center"))

    def screenshot(self, path: str | Path | None = None) -> Path:
        """Save the last rendered frame as PNG (default ``screenshot_<scene>_<step>.png``)."""
        framebuffer, size = self.last_frame
        path = Path(path or f"screenshot_{self.scene_name}_{self.scene.steps:06d}.png")
        self.frame_reader(framebuffer, size).save(path)
        return path
