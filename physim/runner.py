"""``python -m physim run``: run a scene headless, checkpoint it, resume it, export meshes.

::

    python -m physim run cloth --param nx=30 --param wind=[6,0,2] --seconds 20 --out flag.npz \\
        --checkpoint-every 5 --export-obj frames/ --progress
    python -m physim run cloth --seconds 40 --resume flag.npz --out flag.npz

``--seconds`` is the simulated time the run ends at, so a resumed run stops where an
uninterrupted run with the same ``--seconds`` would, in the same state bit for bit (the
checkpoint carries the whole state).  Steps are fixed (``--dt``, default 1/60 s).

Exit codes: 0 done; 2 bad arguments or parameters (``ConfigError``); 3 the simulation diverged
(the last good state is written to ``--out``).  Each failure prints one line saying why.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from .errors import ConfigError, SimulationDiverged

EXIT_OK, EXIT_BAD_ARGUMENTS, EXIT_DIVERGED = 0, 2, 3


def add_parser(subparsers) -> None:
    """Add the ``run`` subcommand to an argparse ``subparsers`` object."""
    from .scenes import BY_NAME

    parser = subparsers.add_parser("run", help="run a scene headless with checkpoints",
                                   description=__doc__.split("::")[0].strip(),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", choices=sorted(BY_NAME), help="which scene")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="a constructor parameter; VALUE is JSON (7, 0.5, [4,0,2.5], true) or a word")
    parser.add_argument("--seconds", type=float, required=True, help="simulated time to end at (s)")
    parser.add_argument("--dt", type=float, default=1.0 / 60.0, help="step length (s), default 1/60")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint file (.npz) written at the end")
    parser.add_argument("--resume", type=Path, help="continue from this checkpoint")
    parser.add_argument("--checkpoint-every", type=float, default=0.0, metavar="SECONDS",
                        help="also write --out every SECONDS of simulated time (0: only at the end)")
    parser.add_argument("--export-obj", type=Path, metavar="DIR",
                        help="write each step's meshes as DIR/frame_NNNNNN.obj")
    parser.add_argument("--progress", action="store_true", help="show a progress bar on stderr")
    parser.set_defaults(handler=run_command)


def parse_params(pairs: list[str]) -> dict:
    """``["n_balls=7", "wind=[1,0,0]", "model=dem"]`` -> ``{"n_balls": 7, "wind": [1, 0, 0], "model": "dem"}``."""
    params = {}
    for pair in pairs:
        key, separator, text = pair.partition("=")
        if not separator or not key:
            raise ConfigError(f"--param must be KEY=VALUE (got {pair!r})")
        try:
            params[key] = json.loads(text)
        except json.JSONDecodeError:
            params[key] = text
    return params


def write_obj(path: Path, draw_list) -> None:
    """Write every mesh of ``draw_list`` into one Wavefront OBJ file (vertices, normals, faces)."""
    import numpy as np

    lines = []
    offset = 1
    for number, mesh in enumerate(draw_list.meshes):
        lines.append(f"o mesh{number}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(mesh.vertices, dtype=float))
        if mesh.normals is not None:
            lines.extend(f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in np.asarray(mesh.normals, dtype=float))
            face = "f {0}//{0} {1}//{1} {2}//{2}"
        else:
            face = "f {0} {1} {2}"
        lines.extend(face.format(a + offset, b + offset, c + offset) for a, b, c in np.asarray(mesh.triangles))
        offset += len(mesh.vertices)
    temporary = path.with_suffix(".obj.tmp")
    temporary.write_text("\n".join(lines) + "\n")
    temporary.replace(path)


class _Progress:
    """A progress bar: tqdm when installed, else a plain percentage line."""

    def __init__(self, total: int, start: int, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled
        self.total = total
        self.last_print = 0.0
        if not enabled:
            return
        try:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=start, unit="step", file=sys.stderr)
        except ImportError:
            pass

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
        elif time.monotonic() - self.last_print > 0.5 or done == self.total:
            self.last_print = time.monotonic()
            print(f"\r{done}/{self.total} steps ({100.0 * done / max(self.total, 1):.0f}%)",
                  end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            print(file=sys.stderr)


def run_command(args: argparse.Namespace) -> int:
    """Carry out ``python -m physim run``; returns the exit code."""
    from . import _validate
    from .scenes import get

    try:
        scene_class = get(args.scene)
        dt = _validate.positive("--dt", args.dt, high=1.0)
        seconds = _validate.number("--seconds", args.seconds, low=0.0)
        every = _validate.number("--checkpoint-every", args.checkpoint_every, low=0.0)
        if args.resume is not None:
            if args.param:
                raise ConfigError("--param cannot be combined with --resume (the checkpoint holds the parameters)")
            scene = scene_class.load(args.resume)
        else:
            scene = scene_class(**parse_params(args.param))
        if args.export_obj is not None:
            args.export_obj.mkdir(parents=True, exist_ok=True)
    except ConfigError as error:
        print(f"physim run: {error}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS
    except TypeError as error:  # an unknown parameter name
        print(f"physim run: bad parameter: {error}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS

    # Step counts, not float time sums, decide when to stop, so resumed runs end on the same step.
    total_steps = int(math.floor(seconds / dt + 1e-9))
    steps_per_checkpoint = int(round(every / dt)) if every > 0 else 0
    progress = _Progress(total_steps, scene.steps, args.progress)
    try:
        while scene.steps < total_steps:
            scene.step(dt)
            if args.export_obj is not None:
                write_obj(args.export_obj / f"frame_{scene.steps:06d}.obj", scene.draw())
            if steps_per_checkpoint and scene.steps % steps_per_checkpoint == 0:
                scene.save(args.out)
            progress.update(scene.steps)
    except SimulationDiverged as error:
        progress.close()
        scene.save(args.out)
        print(f"physim run: {error}; last good state (t = {scene.time:.6g} s) saved to {args.out}", file=sys.stderr)
        return EXIT_DIVERGED
    progress.close()
    scene.save(args.out)
    return EXIT_OK
