"""``python -m physim``: the command line.

Each subcommand is a pair of functions, ``_add_<name>(subparsers)`` registering its arguments
and ``_<name>(arguments) -> int`` running it; :func:`build_parser` lists the ``_add_*``
functions.  To add a subcommand, write the pair and add one line to :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Callable, Sequence


class _OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser that reports a usage error as one line on stderr (exit code 2).

    argparse's default prints the whole usage block first; scripts that read the error
    line, and users, get the reason alone, with a pointer to ``--help``.
    """

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {' '.join(message.split())} (see {self.prog} --help)\n")


def _positive_number(text: str) -> float:
    """argparse type: a finite float > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text!r})")
    return value


def _demo_problems():
    from .problems import HarmonicOscillator, Kepler, Pendulum

    # (title, problem, dt in s): steps small enough that every method stays stable.
    return [("harmonic oscillator, omega = 1 rad/s", HarmonicOscillator(1.0), 0.01),
            ("pendulum, L = 1 m, theta0 = 170 deg", Pendulum(1.0, 9.81, math.radians(170.0)), 0.001),
            ("Kepler orbit, e = 0.5", Kepler(0.5), 0.001)]


def _demo(arguments: argparse.Namespace) -> int:
    """Every problem through every integrator: a table of accuracy, energy drift and cost."""
    from .integrators import METHODS
    from .study import energy_drift, work_precision

    print(f"physim demo: {arguments.periods:g} periods of each problem with each integrator "
          "(the first run compiles the integrator kernels, about 15 s; later runs load them from "
          "the cache)\n")
    for title, problem, dt in _demo_problems():
        t_end = arguments.periods * problem.period
        n_steps = round(t_end / dt)
        print(f"{title}: period {problem.period:.6g} s, {n_steps} steps of dt = {dt:g} s")
        print(f"  {'method':<17} {'dt (s)':>8} {'error':>11} {'energy drift':>13} {'us/step':>9}")
        for method in METHODS:
            row, = work_precision(problem, [method], [dt], t_end)
            drift = energy_drift(problem, method, dt, t_end)
            print(f"  {method:<17} {dt:>8g} {row.error:>11.3e} {drift:>+13.3e} {row.seconds / n_steps * 1e6:>9.4f}")
        print()
    print("error: phase-space distance from the exact solution at the end (m; rad for the pendulum);\n"
          "energy drift: (E_end - E0)/|E0|; us/step: wall-clock microseconds per step (one body).")
    return 0


def _add_demo(subparsers) -> None:
    parser = subparsers.add_parser("demo", help="integrators on the test problems: accuracy, drift and cost",
                                   description=_demo.__doc__)
    parser.add_argument("--periods", type=_positive_number, default=10.0, help="simulated periods per run (default 10)")
    parser.set_defaults(handler=_demo)


def _add_run(subparsers) -> None:
    from .runner import add_parser

    add_parser(subparsers)


#: The ``_add_<name>`` function of every subcommand.
SUBCOMMANDS: list[Callable] = [_add_demo, _add_run]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand of :data:`SUBCOMMANDS`."""
    from . import __version__

    parser = _OneLineErrorParser(prog="python -m physim",
                                 description="physim: vectorised NumPy/Numba real-time physics.")
    parser.add_argument("--version", action="version", version=f"physim {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=_OneLineErrorParser)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    A :class:`physim.errors.ConfigError` that a subcommand did not report itself is printed
    as one line (exit code 2), and Ctrl-C outside a run's step loop as one line (exit code
    130).  Anything else propagates with its traceback: it is a bug, not bad input.
    """
    from .errors import ConfigError

    parser = build_parser()
    arguments = parser.parse_args(argv)
    if not hasattr(arguments, "handler"):
        parser.print_help()
        return 2
    try:
        return arguments.handler(arguments)
    except ConfigError as error:
        print(f"{parser.prog}: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
