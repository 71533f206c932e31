"""Cloth flag: blow a flag on its pole for a few seconds and export the last frame as OBJ.

Run:  python examples/cloth_flag_obj.py [--seconds 5] [--nx 20 --ny 12] [--wind 4 0 2.5] [--out flag.obj]

Prints the largest edge stretch (strain) and the flag tip's height over time, then writes the
final mesh (vertices, per-vertex normals, triangles) to a Wavefront OBJ file that Blender or
any mesh tool opens.
"""

import argparse
from pathlib import Path

import numpy as np

import physim
from physim.runner import write_obj
from physim.scenes.cloth import KINDS


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--nx", type=int, default=20)
    parser.add_argument("--ny", type=int, default=12)
    parser.add_argument("--wind", type=float, nargs=3, default=[4.0, 0.0, 2.5], help="mean wind (m/s)")
    parser.add_argument("--out", type=Path, default=Path("flag.obj"))
    args = parser.parse_args(argv)

    flag = physim.scenes.Cloth(nx=args.nx, ny=args.ny, wind=args.wind)
    stretch = flag.model.kinds == KINDS.index("stretch")  # the grid edges
    edges, rest = flag.model.pairs[stretch], flag.model.rest_lengths[stretch]
    tip = args.nx * args.ny - 1  # bottom row, far from the pole
    dt = 1.0 / 60.0
    for n in range(1, int(round(args.seconds / dt)) + 1):
        flag.step(dt)
        if n % 60 == 0:
            lengths = np.linalg.norm(flag.positions[edges[:, 0]] - flag.positions[edges[:, 1]], axis=1)
            print(f"t = {flag.time:5.2f} s  max strain {np.max(lengths / rest - 1.0):+.4f}  "
                  f"tip at x = {flag.positions[tip, 0]:.3f} m, y = {flag.positions[tip, 1]:.3f} m")
    write_obj(args.out, flag.draw())
    print(f"wrote {args.out} ({len(flag.positions)} vertices, {len(flag.triangles)} triangles)")


if __name__ == "__main__":
    main()
