"""Crafted checkpoints for tests/test_checkpoint_hostile.py: the scenes, the table of every state
array's kind, the mutations, and the worker that loads crafted files in a subprocess.

Run as a script, ``python tests/_crafted_checkpoints.py FOLDER SCENE_KEY CASES_JSON`` loads every
``FOLDER/<case>.npz`` listed in CASES_JSON with the scene's class and prints one line per case:

    OK name              load raised ConfigError
    WRONG name ExcType   load raised another exception
    ACCEPTED name        load succeeded

then ``LOADED``, then steps every accepted scene 3 times (a crafted state may crash the
interpreter: this comes last, and the parent notices a missing line) printing
``STEPPING name`` and ``STEPPED name outcome``, and ``DONE``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DT = 1.0 / 60.0

#: scene key -> (class name, constructor arguments, steps before the save)
SCENES = {
    "granular_pbd": ("Granular", {"n_particles": 200}, 40),
    "granular_dem": ("Granular", {"n_particles": 200, "model": "dem"}, 20),
    "cloth_xpbd": ("Cloth", {"nx": 8, "ny": 6}, 10),
    "cloth_springs": ("Cloth", {"nx": 8, "ny": 6, "model": "springs"}, 10),
    "cradle_rk4": ("NewtonsCradle", {"lifted": 2}, 10),
    "cradle_ab2": ("NewtonsCradle", {"lifted": 2, "integrator": "ab2"}, 10),
}

#: The length parameter whose value a crafted ``params`` replaces by 10**400.
LENGTH_PARAM = {"Granular": "radius", "Cloth": "spacing", "NewtonsCradle": "radius"}
#: A scene of another kind, whose params a crafted checkpoint carries.
OTHER_PARAMS = {
    "Granular": ("NewtonsCradle", {}),
    "Cloth": ("Granular", {"n_particles": 10}),
    "NewtonsCradle": ("Cloth", {"nx": 4, "ny": 3}),
}


@dataclass(frozen=True)
class Field:
    """What a state array holds, which decides the mutations that make it invalid.

    kind : "float" (any sign, e.g. coordinates and velocities), "count" (an integer >= 0),
        "flag" (0 or 1), "index" (a particle index or -1 for none), "ids" (a permutation of
        0..N-1)
    nonneg : a float array documented non-negative (durations, rates, debts, energies)
    empty : the array has no elements in this configuration (no value to make NaN)
    above : for a count, the smallest invalid value ("n": n_particles + 1; 1: a count of steps
        taken with an empty workspace, which must stay 0), or None when any count >= 0 is valid
    """

    kind: str
    nonneg: bool = False
    empty: bool = False
    above: object = None


def granular_fields(model: str) -> dict[str, Field]:
    pbd = model == "pbd"
    return {
        "positions": Field("float"),  # coordinates: negative values are physical
        "velocities": Field("float"),  # negative velocities are physical
        "active": Field("count", above="n"),
        "emitter_rate": Field("float", nonneg=True),
        "emitter_debt": Field("float", nonneg=True),  # particles owed: min(debt + rate dt, slots) - emitted
        "energy_budget": Field("float", nonneg=True),  # kinetic + potential above the lowest centre
        "reference_positions": Field("float"),
        "neighbours_valid": Field("flag"),
        "work": Field("float", empty=pbd),  # (0, N, 3) for pbd
        "integrator_steps": Field("count", above=1 if pbd else None),  # pbd has no workspace: stays 0
        "asleep": Field("flag"),
        "slow_seconds": Field("float", nonneg=True),  # a duration
        "rest_positions": Field("float"),
        "anchor_partners": Field("index"),  # -1 is a free anchor (valid)
        "anchors": Field("float"),  # offsets x_i - x_j: any sign
        "ids": Field("ids"),
        "steps_since_renumbering": Field("count"),
    }


def cloth_fields(model: str) -> dict[str, Field]:
    xpbd = model == "xpbd"
    return {
        "positions": Field("float"),
        "velocities": Field("float"),
        "wind": Field("float"),  # a direction: any sign (its magnitude is bounded: huge)
        "clock": Field("float", nonneg=True),  # gust time, from 0 on
        "work": Field("float", empty=xpbd),  # (0, N, 3) for xpbd
        "count": Field("count", above=1 if xpbd else None),  # xpbd has no workspace: stays 0
    }


def cradle_fields(integrator: str) -> dict[str, Field]:
    rk4 = integrator == "rk4"
    return {
        "angles": Field("float"),  # either side of the vertical
        "angular_velocities": Field("float"),
        "impacts": Field("count"),
        "history": Field("float", empty=rk4),  # (0, N, 3): the fused rk4 keeps no history
        "history_count": Field("count", above=1 if rk4 else None),  # > the history length 0
        "history_step": Field("float", nonneg=True),  # a step length
    }


def fields_of(key: str) -> dict[str, Field]:
    cls, kwargs, _ = SCENES[key]
    if cls == "Granular":
        return granular_fields(kwargs.get("model", "pbd"))
    if cls == "Cloth":
        return cloth_fields(kwargs.get("model", "xpbd"))
    return cradle_fields(kwargs.get("integrator", "rk4"))


def _set_last(array: np.ndarray, value) -> np.ndarray:
    out = array.copy()
    out.reshape(-1)[-1] = value
    return out


def _one_row_more(array: np.ndarray) -> np.ndarray:
    if array.shape[0] == 0:
        return np.zeros((1,) + array.shape[1:], dtype=array.dtype)
    return np.concatenate([array, array[-1:]])


def field_mutations(field: Field) -> list[str]:
    """The mutations of one state array (names; ``mutate`` applies them).  Not applicable:
    NaN/huge/negative of an empty array (no element), NaN of an integer array, negative values
    of a signed physical quantity (coordinates, velocities, angles, offsets), -1 of an index
    (-1 means "none")."""
    names = ["dtype", "shape", "missing"]
    if field.kind == "float":
        if not field.empty:
            names += ["nan", "inf", "huge"]
            if field.nonneg:
                names.append("negative")
        return names
    names.append("huge")
    if field.kind != "index":
        names.append("minus1")
    names.append("minus2")
    if field.kind == "count" and field.above is not None:
        names.append("above")
    if field.kind == "flag":
        names.append("two")
    if field.kind == "index":
        names += ["n", "1e9"]
    if field.kind == "ids":
        names += ["n", "duplicate"]
    return names


def mutate(array: np.ndarray, field: Field, mutation: str, n: int) -> np.ndarray | None:
    """The mutated copy (None: remove the array)."""
    if mutation == "dtype":
        return array.astype(np.int64 if array.dtype.kind == "f" else np.float64)
    if mutation == "shape":
        return _one_row_more(array)
    if mutation == "missing":
        return None
    if mutation == "nan":
        return _set_last(array, np.nan)
    if mutation == "inf":
        return _set_last(array, -np.inf)
    if mutation == "huge":
        return _set_last(array, 1e300 if array.dtype.kind == "f" else 2**62)
    if mutation == "negative":
        return _set_last(array, -1.0)
    if mutation == "minus1":
        return _set_last(array, -1)
    if mutation == "minus2":
        return _set_last(array, -2)
    if mutation == "above":
        return _set_last(array, n + 1 if field.above == "n" else field.above)
    if mutation == "two":
        return _set_last(array, 2)
    if mutation == "n":
        return _set_last(array, n)
    if mutation == "1e9":
        return _set_last(array, 10**9)
    if mutation == "duplicate":
        out = array.copy()
        out[-1] = out[0]
        return out
    raise AssertionError(mutation)


#: Header and whole-file cases (names).  Values are built in ``header_cases``.
HEADER_CASES = [
    "format_version_abc", "format_version_list", "format_version_2", "format_version_missing",
    "scene_other", "scene_int",
    "time_abc", "time_nan", "time_negative", "time_inf", "time_array",
    "steps_negative", "steps_fraction", "steps_abc",
    "params_not_json", "params_huge_length", "params_nan_length", "params_nested_100000",
    "params_other_scene", "params_list", "params_unknown_key", "params_missing",
    "state_unknown_array", "state_object_array",
    "file_plain_npy", "file_random_bytes", "file_empty", "file_truncated",
]


def case_names(key: str) -> list[str]:
    names = [f"state-{name}-{mutation}" for name, field in fields_of(key).items()
             for mutation in field_mutations(field)]
    return names + HEADER_CASES


def _write(path: Path, contents: dict) -> None:
    with open(path, "wb") as stream:
        np.savez(stream, **contents)


def write_cases(key: str, base: Path, folder: Path) -> list[str]:
    """Write every crafted checkpoint of ``key`` into ``folder``; return the case names."""
    import physim.scenes as scenes

    cls_name, kwargs, _ = SCENES[key]
    with np.load(base, allow_pickle=False) as archive:
        original = {name: archive[name] for name in archive.files}
    params = json.loads(str(original["params"]))
    n = int(params.get("n_particles", 0))
    written = []
    for name, field in fields_of(key).items():
        for mutation in field_mutations(field):
            contents = dict(original)
            array = mutate(original["state/" + name], field, mutation, n)
            if array is None:
                del contents["state/" + name]
            else:
                contents["state/" + name] = array
            case = f"state-{name}-{mutation}"
            _write(folder / f"{case}.npz", contents)
            written.append(case)

    length = LENGTH_PARAM[cls_name]
    other_cls, other_kwargs = OTHER_PARAMS[cls_name]
    other_params = getattr(scenes, other_cls)(**other_kwargs).params
    marker = 123456.789
    swapped = json.dumps({**params, length: marker}, sort_keys=True)
    header = {
        "format_version_abc": {"format_version": np.array("abc")},
        "format_version_list": {"format_version": np.array([1, 1])},
        "format_version_2": {"format_version": np.array(2)},
        "format_version_missing": {"format_version": None},
        "scene_other": {"scene": np.array("cradle" if cls_name != "NewtonsCradle" else "cloth")},
        "scene_int": {"scene": np.array(5)},
        "time_abc": {"time": np.array("abc")},
        "time_nan": {"time": np.array(np.nan)},
        "time_negative": {"time": np.array(-1.0)},
        "time_inf": {"time": np.array(np.inf)},
        "time_array": {"time": np.array([1.0, 2.0])},
        "steps_negative": {"steps": np.array(-1)},
        "steps_fraction": {"steps": np.array(1.5)},
        "steps_abc": {"steps": np.array("abc")},
        "params_not_json": {"params": np.array("{not json")},
        "params_huge_length": {"params": np.array(swapped.replace(repr(marker), "1" + "0" * 400))},
        "params_nan_length": {"params": np.array(swapped.replace(repr(marker), "NaN"))},
        "params_nested_100000": {"params": np.array("[" * 100_000 + "]" * 100_000)},
        "params_other_scene": {"params": np.array(json.dumps(other_params))},
        "params_list": {"params": np.array("[1, 2]")},
        "params_unknown_key": {"params": np.array(json.dumps({**params, "bogus": 1}))},
        "params_missing": {"params": None},
        "state_unknown_array": {"state/bogus": np.zeros(3)},
    }
    for case, changes in header.items():
        contents = dict(original)
        for name, value in changes.items():
            if value is None:
                del contents[name]
            else:
                contents[name] = value
        _write(folder / f"{case}.npz", contents)
        written.append(case)

    first = next(iter(fields_of(key)))
    objects = dict(original)
    objects["state/" + first] = np.array([object()] * original["state/" + first].shape[0], dtype=object)
    with open(folder / "state_object_array.npz", "wb") as stream:
        np.savez(stream, **objects)  # pickled: load must refuse it (allow_pickle=False)
    written.append("state_object_array")
    with open(folder / "file_plain_npy.npz", "wb") as stream:
        np.save(stream, original["state/" + first])
    written.append("file_plain_npy")
    (folder / "file_random_bytes.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    written.append("file_random_bytes")
    (folder / "file_empty.npz").write_bytes(b"")
    written.append("file_empty")
    data = base.read_bytes()
    (folder / "file_truncated.npz").write_bytes(data[: len(data) // 2])
    written.append("file_truncated")
    assert sorted(written) == sorted(case_names(key)), "case list and written files disagree"
    return written


def worker(folder: Path, key: str, cases: list[str]) -> None:
    import physim.scenes as scenes
    from physim import ConfigError

    cls = getattr(scenes, SCENES[key][0])
    accepted = []
    for case in cases:
        try:
            scene = cls.load(folder / f"{case}.npz")
        except ConfigError:
            print("OK", case, flush=True)
        except Exception as error:  # noqa: BLE001 - reported to the parent
            print("WRONG", case, type(error).__name__, flush=True)
        else:
            accepted.append((case, scene))
            print("ACCEPTED", case, flush=True)
    print("LOADED", flush=True)
    for case, scene in accepted:
        print("STEPPING", case, flush=True)
        try:
            for _ in range(3):
                scene.step(DT)
            outcome = "stepped"
        except Exception as error:  # noqa: BLE001
            outcome = type(error).__name__
        print("STEPPED", case, outcome, flush=True)
    print("DONE", flush=True)


if __name__ == "__main__":
    worker(Path(sys.argv[1]), sys.argv[2], json.loads(Path(sys.argv[3]).read_text()))
