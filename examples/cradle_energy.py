"""Newton's cradle: lift two balls, watch two leave, and check the energy stays put.

Run:  python examples/cradle_energy.py [--seconds 10] [--lifted 2] [--out cradle.csv]

Writes one CSV row per 1/60 s step (time, every ball's angle in degrees, total energy in J),
plots it to a PNG beside the CSV when matplotlib is installed, and prints how far the total
energy moved and which balls swung highest.
"""

import argparse
from pathlib import Path

import numpy as np

import physim


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--lifted", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("cradle.csv"))
    args = parser.parse_args(argv)

    cradle = physim.scenes.NewtonsCradle(n_balls=5, lifted=args.lifted, angle_deg=30.0)
    dt = 1.0 / 60.0
    n_steps = int(round(args.seconds / dt))
    rows = np.empty((n_steps + 1, 2 + len(cradle.angles)))
    rows[0] = [0.0, *np.degrees(cradle.angles), cradle.energy()["total"]]
    for n in range(1, n_steps + 1):
        cradle.step(dt)
        rows[n] = [cradle.time, *np.degrees(cradle.angles), cradle.energy()["total"]]

    header = "time_s," + ",".join(f"ball{i}_deg" for i in range(len(cradle.angles))) + ",energy_J"
    np.savetxt(args.out, rows, delimiter=",", header=header, comments="")
    energy = rows[:, -1]
    print(f"{n_steps} steps: total energy {energy[0]:.6f} J -> {energy[-1]:.6f} J "
          f"(relative change {(energy[-1] - energy[0]) / energy[0]:+.2e})")
    peaks = np.abs(rows[:, 1:-1]).max(axis=0)
    print("largest swing per ball (deg):", " ".join(f"{p:.2f}" for p in peaks))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    figure, axis = plt.subplots(figsize=(8, 4))
    for i in range(len(cradle.angles)):
        axis.plot(rows[:, 0], rows[:, 1 + i], label=f"ball {i}")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("angle (deg)")
    axis.legend(loc="upper right")
    figure.tight_layout()
    figure.savefig(args.out.with_suffix(".png"), dpi=100)
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
