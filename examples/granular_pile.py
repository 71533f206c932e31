"""Granular box: pour particles from the emitter onto the cylinders and map the pile's height.

Run:  python examples/granular_pile.py [--particles 2000] [--seconds 15] [--friction 0.5] [--out pile.csv]

Pours ``--particles`` particles from the thesis's emitter, steps the scene for ``--seconds``, then
writes the pile's surface height (the highest particle top in each 0.2 m column of the floor)
as a CSV grid, plots it to a PNG beside it when matplotlib is installed, and prints the kinetic
energy left and the deepest overlap of any contact.
"""

import argparse
from pathlib import Path

import numpy as np

import physim


def surface_heights(positions, radius, low, high, cell=0.2):
    """Highest particle top (m) over each cell x cell column of the floor, 0 where empty."""
    bins = np.round((high[[0, 2]] - low[[0, 2]]) / cell).astype(int)
    columns = np.floor((positions[:, [0, 2]] - low[[0, 2]]) / cell).astype(int).clip(0, bins - 1)
    heights = np.zeros(bins)
    np.maximum.at(heights, (columns[:, 0], columns[:, 1]), positions[:, 1] + radius)
    return heights


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--friction", type=float, default=0.5)
    parser.add_argument("--out", type=Path, default=Path("pile.csv"))
    args = parser.parse_args(argv)

    box = physim.scenes.Granular(n_particles=args.particles, friction=args.friction, emitter_rate=170.0)
    for _ in range(int(round(args.seconds * 60))):
        box.step(1 / 60)
    active = box.positions[: int(box.state.active[0])]
    model = box.model
    heights = surface_heights(active, model.radius, model.box_min, model.box_max)
    np.savetxt(args.out, heights, delimiter=",", fmt="%.4f")
    print(f"{len(active)} particles in the box after {box.time:.1f} s; "
          f"kinetic energy {box.energy()['kinetic']:.4g} J; pile top {heights.max():.3f} m")
    print("deepest overlaps (m):", {name: round(value, 5) for name, value in box.penetrations().items()})
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    figure, axis = plt.subplots(figsize=(5, 4))
    image = axis.imshow(heights.T, origin="lower", extent=[model.box_min[0], model.box_max[0],
                                                          model.box_min[2], model.box_max[2]])
    figure.colorbar(image, label="surface height (m)")
    axis.set_xlabel("x (m)")
    axis.set_ylabel("z (m)")
    figure.tight_layout()
    figure.savefig(args.out.with_suffix(".png"), dpi=100)
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
