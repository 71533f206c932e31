"""Command line: ``python -m viewer [granular|cradle|cloth] [options]`` (see ``--help``)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from physim.errors import ConfigError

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
    parser.add_argument("--out", help="headless: write the frames as PNG files into this directory")
    parser.add_argument("--record", help="write an animation: .gif, animated .png, or .mp4 with imageio-ffmpeg "
                                         "(headless: of the rendered frames; window: of what it shows)")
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


def write_pngs(frames, out_dir: Path, name: str):
    """Pass ``frames`` through, saving frame k as ``out_dir/<name>_kkkk.png`` on the way."""
    from PIL import Image

    out_dir.mkdir(parents=True, exist_ok=True)
    for number, frame in enumerate(frames):
        Image.fromarray(frame).save(out_dir / f"{name}_{number:04d}.png")
        yield frame


def run_headless(scenes, arguments, size) -> None:
    """Render ``arguments.frames`` frames of each scene: PNGs into ``--out`` (only when given)
    and an animation into ``--record`` (one GIF per scene into ``--out`` for several scenes)."""
    from .app import COMPILE_NOTICE, default_factory
    from .offline import _renderer, frames_of, save_animation
    from .progress import Progress

    started = time.perf_counter()
    print(f"viewer: headless EGL renderer: {_renderer().ctx.info['GL_RENDERER']}", file=sys.stderr)
    options = scene_options(arguments)
    for name in scenes:
        print(f"viewer: {name}: {COMPILE_NOTICE}", file=sys.stderr, flush=True)
        scene = default_factory(name)(**options[name])
        with Progress(f"viewer: {name}", arguments.frames) as progress:
            frames = progress.count(frames_of(scene, arguments.frames, size, hud=not arguments.no_hud))
            written = []
            if arguments.out is not None:
                frames = write_pngs(frames, Path(arguments.out), name)
                written.append(f"{Path(arguments.out).resolve()}/{name}_NNNN.png")
            record = arguments.record
            if record and len(scenes) > 1:
                record = str(Path(arguments.out) / f"{name}.gif")
            if record:
                written.append(str(save_animation(record, frames, fps=60.0, name="--record")))
            else:
                for _ in frames:
                    pass
        print(f"viewer: {name}: {arguments.frames} frames written to {' and '.join(written)}")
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
    try:
        if arguments.record is not None:
            from .record import checked_path

            checked_path(arguments.record, "--record")  # before minutes of rendering
        if arguments.demo and not display_available():
            print("viewer: demo: no display, rendering every scene headless into out/", file=sys.stderr)
            arguments.out = arguments.out or "out"
            arguments.record = arguments.record or "demo.gif"
            run_headless(SCENES, arguments, (width, height))
            return 0
        if arguments.headless:
            if arguments.out is None and arguments.record is None:
                print("viewer: --headless writes nothing without --out DIR (PNG frames) or --record FILE "
                      "(.gif, .png or .mp4)", file=sys.stderr)
                return 2
            run_headless((arguments.scene,), arguments, (width, height))
            return 0
    except ConfigError as error:
        print(f"viewer: {error}", file=sys.stderr)
        return 2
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
