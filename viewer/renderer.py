"""Turn a physim DrawList into GL draw calls: one call per batch, whatever its size.

The thesis issued one draw call and one matrix upload per particle from Python; here every batch
is a single instanced call fed from a GPU buffer that is rewritten in place:

=========  ==================================================================================
spheres    ray-cast impostors: one point sprite per sphere (or, when a sphere would exceed the
           largest sprite, one instanced quad); the fragment shader intersects the view ray
           with the sphere and writes its true depth
capsules   a unit capsule mesh, instanced; the vertex shader places it from p0, p1, radius;
           distance LOD per batch from the widest capsule on screen: a line (under 1.5 pixels),
           a 6-sided mesh (under 12 pixels) or a 16-sided one
boxes      a unit cube (solid, lit) or its twelve edges (wire), instanced by min/max corners
meshes     one dynamic vertex buffer (positions + normals) per mesh, rewritten each frame
=========  ==================================================================================

Instance and vertex buffers only grow (to the next power of two) when a batch outgrows them, so
a steady scene re-creates nothing per frame.  Depth reads through Blinn-Phong shading with a
hemisphere ambient term and a soft ground shadow (:mod:`viewer.shadow`, computed on the CPU so
no primitive is drawn twice: on llvmpipe the frame cost is the primitive count).

Frame = 1 call per batch + 1 ground call (+ 1 per HUD text panel); :attr:`Renderer.draw_calls`
counts them.
"""

from __future__ import annotations

import math
from importlib import resources

import moderngl
import numpy as np

from physim.draw import DrawList

from . import shadow
from .camera import OrbitCamera
from .occlusion import visible_spheres
from .shadow import GroundShadow

SKY = (0.78, 0.84, 0.90)
SPHERE_COLOR = (0.25, 0.50, 0.85)
CAPSULE_COLOR = (0.62, 0.62, 0.66)
BOX_COLOR = (0.35, 0.35, 0.38)
MESH_COLOR = (0.80, 0.22, 0.18)
#: Sphere batches this large are occlusion-culled on the CPU first (viewer.occlusion).
CULL_AT_LEAST = 1024
SKY_AMBIENT = (0.34, 0.37, 0.42)  # lighting.glsl's ambient light from straight above
#: Unit vector towards the sun (world space): high and to one side, so shadows fall short.
LIGHT_DIRECTION = np.array([0.45, 0.85, 0.30]) / np.linalg.norm([0.45, 0.85, 0.30])


def load_program(ctx: moderngl.Context, name: str, defines: str = "") -> moderngl.Program:
    """Compile ``shaders/<name>.glsl`` (vertex and fragment sections, shared lighting prepended).

    ``defines`` (e.g. ``"#define QUADS\n"``) selects a variant.
    """
    shaders = resources.files("viewer") / "shaders"
    lighting = (shaders / "lighting.glsl").read_text()
    source = (shaders / f"{name}.glsl").read_text()
    return ctx.program(
        vertex_shader=f"#version 330 core\n#define VERTEX\n{defines}{source}",
        fragment_shader=f"#version 330 core\n#define FRAGMENT\n{defines}{lighting}\n{source}",
    )


def _capsule_mesh(segments: int = 16, rings: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Unit capsule: vertices (ring x, ring y, along, end) (V, 4) float32 and triangles (T, 3).

    Rows run from the pole at p0 over its hemisphere to the equator, then from p1's equator to
    its pole; the band between the two equators is the cylinder.
    """
    angles = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    rows = []
    for end, latitudes in ((0.0, np.linspace(-math.pi / 2, 0.0, rings + 1)),
                           (1.0, np.linspace(0.0, math.pi / 2, rings + 1))):
        for latitude in latitudes:
            row = np.empty((segments + 1, 4))
            row[:, 0] = math.cos(latitude) * np.cos(angles)
            row[:, 1] = math.cos(latitude) * np.sin(angles)
            row[:, 2] = math.sin(latitude)
            row[:, 3] = end
            rows.append(row)
    vertices = np.concatenate(rows).astype("f4")
    n_rows, width = len(rows), segments + 1
    r, s = np.meshgrid(np.arange(n_rows - 1), np.arange(segments), indexing="ij")
    a = (r * width + s).ravel()
    b, c, d = a + 1, a + width, a + width + 1
    triangles = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype("i4")
    return vertices, triangles


def _cube() -> tuple[np.ndarray, np.ndarray]:
    """Solid unit cube (36, 6) float32 rows (corner xyz, face normal) and its edges (24, 6)."""
    faces = []
    for axis in range(3):
        for side in (0.0, 1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            corners = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 0), (1, 1), (0, 1)):
                corner = np.zeros(3)
                corner[axis], corner[u], corner[v] = side, a, b
                normal = np.zeros(3)
                normal[axis] = 1.0 if side else -1.0
                corners.append(np.concatenate([corner, normal]))
            faces.extend(corners)
    solid = np.array(faces, dtype="f4")
    points = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype="f4")
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(points[i] != points[j]) == 1]
    wire = np.zeros((24, 6), dtype="f4")
    wire[:, :3] = points[np.array(edges).ravel()]
    return solid, wire


def _column(values, n: int, default) -> np.ndarray:
    """``values`` broadcast to n rows; ``default`` where values is None."""
    if values is None:
        values = default
    return np.broadcast_to(np.asarray(values, dtype="f4"), (n,) + np.shape(default))


class _InstanceBuffer:
    """A grow-only GPU buffer plus the CPU staging rows it is written from."""

    def __init__(self, ctx: moderngl.Context, width: int) -> None:
        self.ctx, self.width, self.capacity = ctx, width, 0
        self.buffer: moderngl.Buffer | None = None
        self.staging = np.empty((0, width), dtype="f4")

    def ensure(self, rows: int) -> bool:
        """Make room for ``rows``; True when the buffer was (re)created (VAOs must be rebuilt)."""
        if rows <= self.capacity and self.buffer is not None:
            return False
        self.capacity = max(1 << max(rows - 1, 0).bit_length(), 64)
        if self.buffer is not None:
            self.buffer.release()
        self.buffer = self.ctx.buffer(reserve=self.capacity * self.width * 4, dynamic=True)
        self.staging = np.empty((self.capacity, self.width), dtype="f4")
        return True

    def upload(self, rows: int) -> None:
        self.buffer.write(self.staging[:rows])


class Renderer:
    """Draws DrawLists into the current framebuffer.

    Parameters
    ----------
    ctx : moderngl.Context
        An OpenGL 3.3 core context (window or EGL standalone).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.draw_calls = 0
        self.spheres_drawn = 0  # after occlusion culling, in the last frame
        self.programs = {name: load_program(ctx, name) for name in
                         ("sphere", "capsule", "mesh", "box", "ground", "overlay")}
        self.programs["sphere quads"] = load_program(ctx, "sphere", "#define QUADS\n")
        self.max_sprite_pixels = float(ctx.info["GL_POINT_SIZE_RANGE"][1]) - 8.0
        self.quad = ctx.buffer(np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], dtype="f4"))
        self.capsule_meshes = {"line": (ctx.buffer(np.array([[0, 0, 0, 0], [0, 0, 0, 1]], dtype="f4")), None)}
        for detail, (segments, rings) in (("coarse", (6, 1)), ("fine", (16, 4))):
            vertices, triangles = _capsule_mesh(segments, rings)
            self.capsule_meshes[detail] = (ctx.buffer(vertices), ctx.buffer(triangles))
        solid, wire = _cube()
        self.cube_solid, self.cube_wire = ctx.buffer(solid), ctx.buffer(wire)
        self.ground_vao = ctx.vertex_array(self.programs["ground"], [(self.quad, "2f", "corner")])
        self.overlay_vao = ctx.vertex_array(self.programs["overlay"], [(self.quad, "2f", "corner")])
        self.shadow = GroundShadow(LIGHT_DIRECTION)
        self.shadow_texture = ctx.texture((shadow.RESOLUTION, shadow.RESOLUTION), 1, dtype="f4")
        self.shadow_texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.shadow_texture.repeat_x = self.shadow_texture.repeat_y = False
        self._batches: dict[tuple[str, int], dict] = {}
        self.place_ground(DrawList())

    # --- scene-level settings ---------------------------------------------------------------
    def place_ground(self, drawlist: DrawList) -> None:
        """Put the ground plane under the scene, sized to it.

        physim's scenes stand on y = 0, so the plane lies there unless a sphere centre, capsule
        end or mesh vertex lies more than 1 cm lower (boxes do not count: they may be the
        scene's own floor slab).  It is lifted 1 mm so that it, with its shadows, covers a
        scene's own floor at the same height.
        """
        low, high = drawlist.bounds()
        points = ([b.centers for b in drawlist.spheres] + [b.p0 for b in drawlist.capsules]
                  + [b.p1 for b in drawlist.capsules] + [b.vertices for b in drawlist.meshes])
        lowest = min((float(np.min(p[:, 1])) for p in points if len(p)), default=0.0)
        center = 0.5 * (low + high)
        half = float(max(high[0] - low[0], high[2] - low[2], high[1] - low[1])) + 1.0
        self.ground_y = (0.0 if lowest > -0.01 else lowest) + 1e-3
        self.ground = (float(center[0] - half), float(center[2] - half), 1.0 / (2 * half), 1.0 / (2 * half))
        self.shadow.place(self.ground_y, self.ground[0], self.ground[1], 2 * half)
        self.tile = 10.0 ** math.floor(math.log10(max(half / 4.0, 1e-3)))

    def clear_batches(self) -> None:
        """Free every batch's GPU buffers (on a scene switch)."""
        for gpu in self._batches.values():
            for item in gpu["gl"].values():
                item.release()
            gpu["instances"].buffer.release()
        self._batches.clear()

    # --- drawing ----------------------------------------------------------------------------
    def _render(self, vao: moderngl.VertexArray, mode: int, vertices: int = -1, instances: int = 1) -> None:
        vao.render(mode, vertices=vertices, instances=instances)
        self.draw_calls += 1

    def _set_common(self, view: np.ndarray, projection: np.ndarray) -> None:
        light_view = view[:3, :3] @ LIGHT_DIRECTION
        up_view = view[:3, :3] @ np.array([0.0, 1.0, 0.0])
        halfway_view = (light_view + np.array([0.0, 0.0, 1.0])) / np.linalg.norm(light_view + np.array([0.0, 0.0, 1.0]))
        for program in self.programs.values():
            for name, value in (("view", view.T), ("projection", projection.T)):
                if name in program:
                    program[name].write(np.ascontiguousarray(value, dtype="f4"))
            for name, value in (("light_direction_view", light_view), ("up_view", up_view),
                                ("halfway_view", halfway_view)):
                if name in program:
                    program[name].value = tuple(float(x) for x in value)
            if "ground" in program:
                program["ground"].value = self.ground
            if "ground_y" in program:
                program["ground_y"].value = self.ground_y

    def render(self, drawlist: DrawList, camera: OrbitCamera, framebuffer: moderngl.Framebuffer,
               size: tuple[int, int]) -> None:
        """Draw ``drawlist`` seen by ``camera`` into ``framebuffer`` of ``size`` (width, height) pixels."""
        width, height = size
        ctx = self.ctx
        view, projection = camera.view(), camera.projection(width / max(height, 1))
        self._set_common(view, projection)
        self.spheres_drawn = 0
        for name in ("sphere", "sphere quads"):
            self.programs[name]["viewport_size"] = (float(width), float(height))
        self._sprite_scale = projection[1, 1] * 0.5 * height  # pixels per metre at unit depth
        self._eye, self._forward = camera.eye, -view[2, :3]
        self._view, self._size, self._distance = view, (width, height), camera.distance
        spheres = [self._prepare_spheres(i, b) for i, b in enumerate(drawlist.spheres)]
        capsules = [self._prepare_capsules(i, b) for i, b in enumerate(drawlist.capsules)]
        boxes = [self._prepare_boxes(i, b) for i, b in enumerate(drawlist.boxes)]
        meshes = [self._prepare_mesh(i, b) for i, b in enumerate(drawlist.meshes)]

        self.shadow_texture.write(self.shadow.update(drawlist))

        framebuffer.use()
        ctx.viewport = (0, 0, width, height)
        framebuffer.clear(*SKY, 1.0)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        ground = self.programs["ground"]
        ground["tile"], ground["sky"] = self.tile, SKY
        # lighting.glsl's shade() for the normal +y, without the specular term: sky ambient + diffuse.
        ground["light"] = tuple(float(a + 0.8 * LIGHT_DIRECTION[1]) for a in SKY_AMBIENT)
        self.shadow_texture.use(0)
        ground["shadow_texture"] = 0
        for gpu, n, sprites in spheres:
            if sprites:
                self._render(gpu["gl"]["points"], moderngl.POINTS, n)
            else:
                self._render(gpu["gl"]["quads"], moderngl.TRIANGLE_STRIP, 4, n)
        for gpu, n, detail in capsules:
            self._render(gpu["gl"][detail], moderngl.LINES if detail == "line" else moderngl.TRIANGLES, -1, n)
        box_program = self.programs["box"]
        for gpu, n, wire in boxes:
            box_program["wire"] = int(wire)
            self._render(gpu["gl"]["vao"], moderngl.LINES if wire else moderngl.TRIANGLES, 24 if wire else 36, n)
        mesh_program = self.programs["mesh"]
        for gpu, batch in meshes:
            mesh_program["has_normals"] = int(batch.normals is not None)
            mesh_program["double_sided"] = int(batch.double_sided)
            mesh_program["color"] = tuple(float(c) for c in (MESH_COLOR if batch.color is None else batch.color))
            self._render(gpu["gl"]["vao"], moderngl.TRIANGLES)
        # The ground last: where objects cover it, its fragments fail the depth test early.
        self._render(self.ground_vao, moderngl.TRIANGLE_STRIP)

    def draw_overlay(self, texture: moderngl.Texture, rectangle: tuple[float, float, float, float]) -> None:
        """Blend ``texture`` over the frame in ``rectangle`` (x0, y0, x1, y1 in NDC)."""
        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        texture.use(0)
        self.programs["overlay"]["text"] = 0
        self.programs["overlay"]["rectangle"] = rectangle
        self._render(self.overlay_vao, moderngl.TRIANGLE_STRIP)
        ctx.disable(moderngl.BLEND)

    # --- per-batch GPU resources --------------------------------------------------------------
    def _instances(self, key: tuple[str, int], width: int, rows: int, build) -> dict:
        """The batch's GPU resources with room for ``rows`` instances.

        ``build(buffer)`` makes the batch's VAOs (and any other GL objects) for a new buffer.
        """
        gpu = self._batches.get(key)
        if gpu is None:
            gpu = self._batches[key] = {"instances": _InstanceBuffer(self.ctx, width), "gl": {}}
        if gpu["instances"].ensure(rows):
            self._rebuild(gpu, build)
        return gpu

    @staticmethod
    def _rebuild(gpu: dict, build) -> None:
        for item in gpu["gl"].values():
            item.release()
        gpu["gl"] = build(gpu["instances"].buffer)

    def _prepare_spheres(self, index: int, batch) -> tuple[dict, int, bool]:
        """Upload a sphere batch; the bool says whether point sprites can hold every sphere."""
        n = len(batch.centers)

        def build(buffer):
            return {
                "points": self.ctx.vertex_array(self.programs["sphere"], [
                    (buffer, "3f 1f 3f", "center", "radius", "color")]),
                "quads": self.ctx.vertex_array(self.programs["sphere quads"], [
                    (self.quad, "2f", "corner"),
                    (buffer, "3f 1f 3f/i", "center", "radius", "color")]),
            }

        gpu = self._instances(("spheres", index), 7, n, build)
        rows = gpu["instances"].staging
        rows[:n, 0:3] = batch.centers
        rows[:n, 3] = _column(batch.radii, n, 0.0)
        rows[:n, 4:7] = _column(batch.colors, n, SPHERE_COLOR)
        if n >= CULL_AT_LEAST:
            keep = gpu.setdefault("keep", np.empty(0, dtype=bool))
            if len(keep) < n:
                keep = gpu["keep"] = np.empty(len(rows), dtype=bool)
            # Tiles about 1/3 of a typical sphere's screen radius (at least 2 pixels, which bounds
            # the cost), so that discs cover whole tiles.
            typical = float(np.max(rows[:n, 3])) * self._sprite_scale / self._distance
            tile = int(min(max(typical / 3.0, 2.0), 16.0))
            drawn = visible_spheres(rows[:n, 0:3], rows[:n, 3], self._view, self._sprite_scale,
                                    self._size[0], self._size[1], tile, keep[:n])
            rows[:drawn] = rows[:n][keep[:n]]
            n = drawn
        self.spheres_drawn += n
        gpu["instances"].upload(n)
        # The sprite holds the silhouette widened by up to 1.3 at the frame corners (sphere.glsl).
        return gpu, n, 2.6 * self._largest_on_screen(rows[:n, 0:3], rows[:n, 3]) < self.max_sprite_pixels

    def _largest_on_screen(self, points: np.ndarray, radii: np.ndarray) -> float:
        """Largest screen radius (pixels) of spheres of ``radii`` at ``points`` in front of the camera."""
        depth = (points - self._eye) @ self._forward
        in_front = depth > 1e-3
        if not np.any(in_front):
            return 0.0
        return float(np.max(radii[in_front] / depth[in_front])) * self._sprite_scale

    def _prepare_capsules(self, index: int, batch) -> tuple[dict, int, str]:
        """Upload a capsule batch; also say which mesh detail ('coarse'/'fine') it needs."""
        n = len(batch.p0)

        def build(buffer):
            return {detail: self.ctx.vertex_array(self.programs["capsule"], [
                (vertices, "2f 1f 1f", "ring", "along", "end"),
                (buffer, "3f 3f 1f 3f/i", "p0", "p1", "radius", "color")], index_buffer=indices)
                for detail, (vertices, indices) in self.capsule_meshes.items()}

        gpu = self._instances(("capsules", index), 10, n, build)
        rows = gpu["instances"].staging
        rows[:n, 0:3], rows[:n, 3:6] = batch.p0, batch.p1
        rows[:n, 6] = _column(batch.radii, n, 0.0)
        rows[:n, 7:10] = _column(batch.colors, n, CAPSULE_COLOR)
        gpu["instances"].upload(n)
        widest = self._largest_on_screen(np.concatenate([rows[:n, 0:3], rows[:n, 3:6]]), np.tile(rows[:n, 6], 2))
        return gpu, n, "line" if widest < 0.75 else "coarse" if widest < 6.0 else "fine"

    def _prepare_boxes(self, index: int, batch) -> tuple[dict, int, bool]:
        n = len(batch.min)
        wire = bool(batch.wire)

        def build(buffer):
            if wire:
                geometry = (self.cube_wire, "3f 12x", "unit")
            else:
                geometry = (self.cube_solid, "3f 3f", "unit", "face_normal")
            return {"vao": self.ctx.vertex_array(self.programs["box"], [
                geometry, (buffer, "3f 3f 3f/i", "low", "high", "color")])}

        key = ("wire boxes" if wire else "boxes", index)
        gpu = self._instances(key, 9, n, build)
        rows = gpu["instances"].staging
        rows[:n, 0:3], rows[:n, 3:6] = batch.min, batch.max
        rows[:n, 6:9] = _column(batch.colors, n, BOX_COLOR)
        gpu["instances"].upload(n)
        return gpu, n, wire

    def _prepare_mesh(self, index: int, batch) -> tuple[dict, object]:
        n = len(batch.vertices)
        key = ("mesh", index)
        previous = self._batches.get(key)
        triangles = np.ascontiguousarray(batch.triangles, dtype="i4")

        def build(buffer):
            indices = self.ctx.buffer(triangles)
            return {"indices": indices, "vao": self.ctx.vertex_array(
                self.programs["mesh"], [(buffer, "3f 3f", "position", "normal")], index_buffer=indices)}

        gpu = self._instances(key, 6, n, build)
        if previous is not None and gpu.get("triangles_shape") != triangles.shape:
            self._rebuild(gpu, build)  # same vertex capacity, new topology: new index buffer
        gpu["triangles_shape"] = triangles.shape
        rows = gpu["instances"].staging
        rows[:n, 0:3] = batch.vertices
        rows[:n, 3:6] = 0.0 if batch.normals is None else batch.normals
        gpu["instances"].upload(n)
        return gpu, batch
