"""Command line: ``python -m viewer [granular|cradle|cloth] [options]`` (see ``--help``)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

SCENES = ("granular", "cradle", "cloth")
NO_DISPLAY = ("viewer: no display found (DISPLAY and WAYLAND_DISPLAY are not set), so no window can open.\n"
              "Render offscreen instead, e.g.:\n"
              "  python -m viewer {scene} --headless --frames 120 --out out/\n"
              "  python -m viewer {scene} --headless --frames 300 --record out/{scene}.gif")


def display_available() -> bool:
    """Whether a window can open: on Linux an X11 or Wayland display must be named."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m viewer", description=__doc__)
    parser.add_argument("scene", nargs="?", default="granular", choices=SCENES)
    parser.add_argument("--headless", action="store_true", help="render offscreen through EGL (no display needed)")
    parser.add_argument("--frames", type=int, default=120, help="frames to render headless (default 120)")
    parser.add_argument("--out", default="out", help="directory for headless PNG frames (default out/)")
    parser.add_argument("--record", help="also write an animation: a .gif, or .mp4 with imageio-ffmpeg installed")
    parser.add_argument("--size", default="1280x720", help="frame size WIDTHxHEIGHT in pixels (default 1280x720)")
    parser.add_argument("--particles", type=int, help="granular: number of particles")
    parser.add_argument("--balls", type=int, help="cradle: number of balls")
    parser.add_argument("--grid", type=int, nargs=2, metavar=("NX", "NY"), help="cloth: particles along x and y")
    parser.add_argument("--no-hud", action="store_true", help="headless: leave the HUD text out of the frames")
    parser.add_argument("--demo", action="store_true",
                        help="a window if a display exists, otherwise headless renders of all scenes into out/")
    return parser.parse_args(argv)


def scene_options(arguments: argparse.Namespace) -> dict:
    """Constructor keyword arguments per scene from the command line."""
    options: dict = {name: {} for name in SCENES}
    if arguments.particles is not None:
        options["granular"]["n_particles"] = arguments.particles
    if arguments.balls is not None:
        options["cradle"]["n_balls"] = arguments.balls
    if arguments.grid is not None:
        options["cloth"]["nx"], options["cloth"]["ny"] = arguments.grid
    return options


def run_headless(scenes, arguments, size) -> None:
    from .app import Viewer
    from .headless import Offscreen, create_context, render_frames

    started = time.perf_counter()
    ctx = create_context()
    print(f"viewer: headless EGL renderer: {ctx.info['GL_RENDERER']}", file=sys.stderr)
    viewer = Viewer(ctx, scene_options(arguments))
    offscreen = Offscreen(ctx, size)
    for name in scenes:
        viewer.load_scene(name)
        record = arguments.record
        if record and len(scenes) > 1:
            record = str(Path(arguments.out) / f"{name}.gif")
        paths = render_frames(viewer, offscreen, arguments.frames, arguments.out, record, hud=not arguments.no_hud)
        animation = f" and {paths[-1]}" if record else ""
        print(f"viewer: {name}: {arguments.frames} frames written to {Path(arguments.out).resolve()}/"
              f"{name}_NNNN.png{animation}")
    print(f"viewer: done in {time.perf_counter() - started:.1f} s", file=sys.stderr)


def main(argv=None) -> int:
    arguments = parse_arguments(argv)
    try:
        width, height = (int(part) for part in arguments.size.lower().split("x"))
    except ValueError:
        print(f"viewer: --size must look like 1280x720 (got {arguments.size!r})", file=sys.stderr)
        return 2
    if arguments.frames < 1 or width < 16 or height < 16:
        print("viewer: --frames must be >= 1 and --size at least 16x16", file=sys.stderr)
        return 2
    if arguments.demo and not display_available():
        print("viewer: demo: no display, rendering every scene headless into out/", file=sys.stderr)
        arguments.record = arguments.record or "demo.gif"
        run_headless(SCENES, arguments, (width, height))
        return 0
    if arguments.headless:
        run_headless((arguments.scene,), arguments, (width, height))
        return 0
    if not display_available():
        print(NO_DISPLAY.format(scene=arguments.scene), file=sys.stderr)
        return 2
    from .window import run_window

    try:
        run_window(arguments.scene, (width, height), scene_options(arguments), arguments.record)
    except Exception as error:  # pyglet's NoSuchDisplayException has no common public base
        if type(error).__name__ == "NoSuchDisplayException":
            print(NO_DISPLAY.format(scene=arguments.scene) + f"\n({error})", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
