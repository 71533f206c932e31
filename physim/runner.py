"""``python -m physim run``: run a scene headless, checkpoint it, resume it, export meshes.

::

    python -m physim run cloth --param nx=30 --param wind=[6,0,2] --seconds 20 --out flag.npz \\
        --checkpoint-every 5 --export-obj frames/ --progress
    python -m physim run cloth --seconds 40 --resume flag.npz --out flag.npz

``--seconds`` is the simulated time the run ends at, so a resumed run stops where an
uninterrupted run with the same ``--seconds`` would, in the same state bit for bit (the
checkpoint carries the whole state).  Steps are fixed (``--dt`` in (0, 1] s, default 1/60 s),
and a run may need at most 10**8 of them (``--seconds / --dt``).  ``--checkpoint-every`` is
rounded to whole steps (at least one).

Every argument is checked before the first step: the numbers, the ``--param`` names (an
unknown one is reported with the list of valid names) and values, the checkpoint given to
``--resume``, and that ``--out`` names a file in an existing, writable folder.

On success one line on stdout gives the scene, the simulated time, the steps, the wall time
and the output file.  A ``--resume`` checkpoint already at or past ``--seconds`` is reported
as nothing to do, and nothing is written.

Exit codes (each failure prints one line on stderr saying why):

- 0: done, or nothing to do;
- 2: bad arguments, parameters or checkpoint; nothing was run or written;
- 3: the simulation diverged; the last good state is written to ``--out``;
- 4: a checkpoint (periodic or final) or an OBJ frame could not be written; the run stops
  there and the line says which file failed and where the state is;
- 130: interrupted (Ctrl-C): the current step finishes and its state is written to ``--out``;
  a second Ctrl-C stops at once, without saving.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import signal
import sys
import time
from pathlib import Path

from . import _files
from ._validate import abbreviate
from .errors import ConfigError, SimulationDiverged

EXIT_OK, EXIT_BAD_ARGUMENTS, EXIT_DIVERGED, EXIT_WRITE_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 4, 130

#: Most steps one run may need (``--seconds / --dt``): about 19 simulated days at 1/60 s.
#: The messages and the help text spell it out as 10**8.
MAX_STEPS = 10**8

#: Longest message printed: a hostile value (a 100,000-character --param) must not flood the terminal.
_MAX_MESSAGE = 400


def add_parser(subparsers) -> None:
    """Add the ``run`` subcommand to an argparse ``subparsers`` object."""
    from .scenes import BY_NAME

    parser = subparsers.add_parser("run", help="run a scene headless with checkpoints",
                                   description=__doc__.split("::")[0].strip().replace("``", ""),
                                   epilog=__doc__.split("::")[1].strip("\n").replace("``", ""),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene", choices=sorted(BY_NAME), help="which scene")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="a constructor parameter; VALUE is JSON (7, 0.5, [4,0,2.5], true) or a word")
    parser.add_argument("--seconds", type=float, required=True,
                        help="simulated time to end at (s); the run may need at most 10**8 steps (--seconds / --dt)")
    parser.add_argument("--dt", type=float, default=1.0 / 60.0, help="step length (s), in (0, 1], default 1/60")
    parser.add_argument("--out", type=Path, required=True,
                        help="checkpoint file (.npz) written at the end, in an existing writable folder")
    parser.add_argument("--resume", type=Path, help="continue from this checkpoint")
    parser.add_argument("--checkpoint-every", type=float, default=0.0, metavar="SECONDS",
                        help="also write --out every SECONDS of simulated time (0: only at the end)")
    parser.add_argument("--export-obj", type=Path, metavar="DIR",
                        help="write each step's meshes as DIR/frame_NNNNNN.obj")
    parser.add_argument("--progress", action="store_true", help="show a progress bar on stderr")
    parser.set_defaults(handler=run_command)


def _report(message: str, stream=None) -> None:
    """Print ``physim run: message`` as one line (newlines folded, length capped)."""
    text = abbreviate(" ".join(str(message).split()), _MAX_MESSAGE)
    print(f"physim run: {text}", file=sys.stderr if stream is None else stream, flush=True)


def parse_params(pairs: list[str]) -> dict:
    """``["n_balls=7", "wind=[1,0,0]", "model=dem"]`` -> ``{"n_balls": 7, "wind": [1, 0, 0], "model": "dem"}``.

    Raises
    ------
    ConfigError
        A pair is not ``KEY=VALUE``, a key is given twice, or a VALUE is JSON that Python
        cannot hold (nested too deeply, an integer of more than 4300 digits).
    """
    params = {}
    for pair in pairs:
        key, separator, text = pair.partition("=")
        if not separator or not key:
            raise ConfigError(f"--param must be KEY=VALUE (got {abbreviate(pair)!r})")
        if key in params:
            raise ConfigError(f"--param {key!r} is given twice")
        try:
            params[key] = json.loads(text)
        except json.JSONDecodeError:
            params[key] = text  # not JSON: a word such as model=dem
        except RecursionError:
            raise ConfigError(f"--param {key}: the value is nested too deeply") from None
        except ValueError as error:  # e.g. an integer beyond Python's digit limit
            raise ConfigError(f"--param {key}: the value cannot be read ({error})") from None
    return params


def check_param_names(scene_class, scene_name: str, params: dict) -> None:
    """Raise ConfigError naming the first key of ``params`` the scene's constructor does not take.

    The message lists the valid names, from the constructor's signature.
    """
    parameters = inspect.signature(scene_class).parameters.values()
    if any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in parameters):
        return  # the constructor takes any keyword: it judges the names itself
    valid = sorted(parameter.name for parameter in parameters
                   if parameter.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))
    for key in params:
        if key not in valid:
            raise ConfigError(f"unknown parameter {abbreviate(key)!r} for {scene_name}; valid: {', '.join(valid)}")


def count_steps(seconds: float, dt: float) -> int:
    """The steps of ``dt`` a run to ``seconds`` takes; ConfigError beyond :data:`MAX_STEPS`."""
    from . import _validate

    dt = _validate.positive("--dt", dt, high=1.0)
    seconds = _validate.number("--seconds", seconds, low=0.0)
    ratio = seconds / dt  # finite inputs, but the quotient may still overflow to inf
    if not ratio <= MAX_STEPS:
        needed = f"{ratio:.3g} steps" if math.isfinite(ratio) else "more steps than a float can count"
        raise ConfigError(f"--seconds {seconds:g} with --dt {dt:g} needs {needed}; "
                          "the limit is 10**8 steps (--seconds / --dt)")
    # The tolerance keeps 0.75 / (1/60) = 44.99999... from losing its last step.
    return int(math.floor(ratio + 1e-9))


def check_output_file(path: Path) -> None:
    """Raise ConfigError unless ``path`` can be written as the ``--out`` checkpoint.

    The folder must exist and accept a new file (tried with a temporary file, then removed);
    ``path`` itself must be absent or a regular file, since a save replaces it by renaming.
    """
    where = str(path)
    folder = path.parent
    try:
        if path.is_dir():
            raise ConfigError(f"--out {where!r} is a folder; give a file name, e.g. {str(path / 'run.npz')!r}")
        if path.exists() and not path.is_file():
            raise ConfigError(f"--out {where!r} exists and is not a regular file")
        if not folder.is_dir():
            problem = "does not exist" if not folder.exists() else "is not a folder"
            raise ConfigError(f"--out {where!r}: the folder {str(folder)!r} {problem}")
        _files.check_writable(folder, path.name + ".")
    except OSError as error:
        raise ConfigError(f"--out {where!r}: cannot write in the folder {str(folder)!r} "
                          f"({error.strerror or error})") from None


def _prepare_export_folder(folder: Path) -> None:
    """Create ``--export-obj``'s folder if needed and check that it accepts files."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--export-obj {str(folder)!r} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _files.check_writable(folder, "frame.")
    except OSError as error:
        raise ConfigError(f"--export-obj {str(folder)!r}: cannot write there ({error.strerror or error})") from None


def _build_scene(scene_class, args: argparse.Namespace):
    """The scene to run: loaded from ``--resume`` or constructed from ``--param`` (both raise
    ConfigError for any bad value, through physim's validation layer)."""
    if args.resume is not None:
        if args.param:
            raise ConfigError("--param cannot be combined with --resume (the checkpoint holds the parameters)")
        try:
            return scene_class.load(args.resume)
        except ConfigError as error:
            # Name the file once: the loader's message may or may not hold the path already.
            where = "" if str(args.resume) in str(error) else f" {str(args.resume)!r}"
            raise ConfigError(f"--resume{where}: {error}") from None
    params = parse_params(args.param)
    check_param_names(scene_class, args.scene, params)
    return scene_class(**params)


def write_obj(path: Path, draw_list) -> None:
    """Write every mesh of ``draw_list`` into one Wavefront OBJ file (vertices, normals, faces).

    The file is written under a temporary name and renamed, so a failed write leaves no
    partial frame.
    """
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
    text = ("\n".join(lines) + "\n").encode()
    _files.write_atomically(path, lambda stream: stream.write(text))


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
            self.bar = None
        elif self.enabled:
            print(file=sys.stderr)
        self.enabled = False  # a second close (an error path after the loop) prints nothing


class _DeferredInterrupt:
    """Hold Ctrl-C (SIGINT) until the current step has finished, so the state saved is whole.

    A step interrupted halfway would leave a half-updated state; with this context manager
    the first Ctrl-C only sets :attr:`requested`, which the loop checks between steps.  A
    second Ctrl-C raises KeyboardInterrupt at once (a step that takes too long).  Outside
    the main thread, where Python cannot install signal handlers, Ctrl-C acts as usual.
    """

    def __enter__(self) -> "_DeferredInterrupt":
        self.requested = False
        self.installed = False
        try:
            self.previous = signal.signal(signal.SIGINT, self._handle)
            self.installed = True
        except ValueError:  # not the main thread
            pass
        return self

    def _handle(self, signal_number, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exception) -> None:
        if self.installed:
            # None: the previous handler was not set from Python; the default is the closest.
            signal.signal(signal.SIGINT, signal.SIG_DFL if self.previous is None else self.previous)


def _save(scene, path: Path) -> str | None:
    """Save ``scene`` to ``path``; None when done, else why it failed (one phrase)."""
    try:
        scene.save(path)
    except (OSError, ConfigError) as error:
        return f"{type(error).__name__}: {error}"
    return None


def _where(scene) -> str:
    """Where ``scene`` is, for messages: ``t = 0.5 s, step 30``."""
    return f"t = {scene.time:.6g} s, step {scene.steps}"


def run_steps(scene, total_steps: int, dt: float, out: Path, *, steps_per_checkpoint: int = 0,
              export_obj: Path | None = None, progress: bool = False) -> int:
    """Step ``scene`` until it has taken ``total_steps`` steps, then save it to ``out``.

    Parameters
    ----------
    scene : physim.scenes.Scene
        The scene, already built or loaded; its ``steps`` count where the run starts.
    total_steps : int
        The step count to end at.
    dt : float
        Step length in s.
    out : pathlib.Path
        Checkpoint written at the end, every ``steps_per_checkpoint`` steps (0: never), and
        on divergence or Ctrl-C.
    export_obj : pathlib.Path or None
        Folder that receives ``frame_NNNNNN.obj`` after every step.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    int
        The exit code: ``EXIT_OK``, ``EXIT_DIVERGED``, ``EXIT_WRITE_FAILED`` or
        ``EXIT_INTERRUPTED``.  Every outcome but success prints one line on stderr.
        Other exceptions of ``scene.step`` (bugs) propagate unchanged.
    """
    bar = _Progress(total_steps, scene.steps, progress)
    with _DeferredInterrupt() as interrupt:
        try:
            while scene.steps < total_steps and not interrupt.requested:
                scene.step(dt)
                if export_obj is not None:
                    frame = export_obj / f"frame_{scene.steps:06d}.obj"
                    try:
                        write_obj(frame, scene.draw())
                    except OSError as error:
                        bar.close()
                        return _stop_after_export_failure(scene, out, frame, error)
                if steps_per_checkpoint and scene.steps % steps_per_checkpoint == 0:
                    reason = _save(scene, out)
                    if reason is not None:
                        bar.close()
                        _report(f"could not write the checkpoint {str(out)!r} at {_where(scene)} ({reason}); "
                                f"stopped; the previous checkpoint, if any, is unchanged")
                        return EXIT_WRITE_FAILED
                bar.update(scene.steps)
        except SimulationDiverged as error:
            bar.close()
            _report(f"{error}; the last good state ({_where(scene)}) {_save_and_say(scene, out)}")
            return EXIT_DIVERGED
        except KeyboardInterrupt:  # a second Ctrl-C, inside a step: the state may be half-updated
            bar.close()
            _report("interrupted twice, during a step; the state was not saved")
            return EXIT_INTERRUPTED
        bar.close()
        if interrupt.requested and scene.steps < total_steps:
            _report(f"interrupted at {_where(scene)}; the state {_save_and_say(scene, out)}")
            return EXIT_INTERRUPTED
        reason = _save(scene, out)
    if reason is not None:
        _report(f"the run finished ({_where(scene)}) but could not be saved to {out} ({reason})")
        return EXIT_WRITE_FAILED
    return EXIT_OK


def _stop_after_export_failure(scene, out: Path, frame: Path, error: OSError) -> int:
    """Report a failed OBJ frame and save the state, so the run can be resumed from it."""
    _report(f"could not write the OBJ frame {str(frame)!r} ({error.strerror or error}); stopped at "
            f"{_where(scene)}; the state {_save_and_say(scene, out)}")
    return EXIT_WRITE_FAILED


def _save_and_say(scene, out: Path) -> str:
    """Save ``scene`` to ``out``; return "saved to OUT" or "could not be saved to OUT (why)"."""
    reason = _save(scene, out)
    return f"saved to {out}" if reason is None else f"could not be saved to {out} ({reason})"


def run_command(args: argparse.Namespace) -> int:
    """Carry out ``python -m physim run``; returns the exit code (see the module docstring)."""
    from . import _validate
    from .scenes import get

    started = time.monotonic()
    try:
        scene_class = get(args.scene)
        dt = _validate.positive("--dt", args.dt, high=1.0)
        total_steps = count_steps(args.seconds, dt)
        every = _validate.number("--checkpoint-every", args.checkpoint_every, low=0.0)
        check_output_file(args.out)
        scene = _build_scene(scene_class, args)
        start_steps = scene.steps
        if args.export_obj is not None and (args.resume is None or start_steps < total_steps):
            _prepare_export_folder(args.export_obj)
    except ConfigError as error:
        _report(error)
        return EXIT_BAD_ARGUMENTS

    if args.resume is not None and start_steps >= total_steps:
        # Stepping back is impossible and rewriting --out with the same state gains nothing.
        _report(f"nothing to do: the checkpoint {str(args.resume)!r} is at t = {scene.time:.6g} s after "
                f"{start_steps} steps, at or past --seconds {args.seconds:g} ({total_steps} steps of "
                f"--dt {dt:g}); nothing written", stream=sys.stdout)
        return EXIT_OK

    # Whole steps, at least one, and no overflow for a period far beyond the run.
    steps_per_checkpoint = max(1, round(min(every / dt, MAX_STEPS + 1.0))) if every > 0 else 0
    code = run_steps(scene, total_steps, dt, args.out, steps_per_checkpoint=steps_per_checkpoint,
                     export_obj=args.export_obj, progress=args.progress)
    if code == EXIT_OK:
        this_run = scene.steps - start_steps
        resumed = f"{this_run} of them in this run, " if args.resume is not None else ""
        _report(f"{args.scene}, {scene.time:.6g} s simulated in {scene.steps} steps "
                f"({resumed}{time.monotonic() - started:.1f} s wall), saved to {args.out}", stream=sys.stdout)
    return code
