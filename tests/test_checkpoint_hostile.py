"""Crafted checkpoints: every state array and header field of a real checkpoint, made invalid one
at a time, must make ``SceneClass.load`` raise ConfigError (tests/_crafted_checkpoints.py has the
table of mutations and why some do not apply to a field).

A crafted state can crash the interpreter when stepped, so the loads run in a subprocess (one per
scene) that prints one line per case; a case without a line crashed it.  An accepted checkpoint
is stepped 3 times there to expose crashes, and its test reports what stepping did.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import physim.scenes as scenes

sys.path.insert(0, str(Path(__file__).parent))
import _crafted_checkpoints as crafted  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WORKER = Path(crafted.__file__).resolve()
TIMEOUT = 300  # s per worker run (a loaded 2-core machine, a warm Numba cache)
MAX_RUNS = 12  # worker runs per scene: the first, then one more after each crash


def _scene(key: str):
    cls_name, kwargs, steps = crafted.SCENES[key]
    scene = getattr(scenes, cls_name)(**kwargs)
    for _ in range(steps):
        scene.step(crafted.DT)
    return scene


def _run_worker(folder: Path, key: str, cases: list[str], index: int) -> tuple[list[str], int | None]:
    manifest = folder / f"cases-{index}.json"
    manifest.write_text(json.dumps(cases))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    try:
        done = subprocess.run([sys.executable, str(WORKER), str(folder), key, str(manifest)], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT)
    except subprocess.TimeoutExpired as expired:
        output = expired.stdout or ""
        if isinstance(output, bytes):
            output = output.decode(errors="replace")
        return output.splitlines(), None
    return done.stdout.splitlines(), done.returncode


def _outcomes(key: str, folder: Path) -> dict[str, str]:
    """Case -> "OK", or what went wrong: the worker runs again after a crash on the cases left."""
    scene = _scene(key)
    base = folder / "base.npz"
    scene.save(base)
    cases = crafted.write_cases(key, base, folder)
    loads: dict[str, str] = {}
    steps: dict[str, str] = {}
    pending = list(cases)
    for index in range(MAX_RUNS):
        lines, code = _run_worker(folder, key, pending, index)
        stepping = None
        finished = False
        for line in lines:
            word, _, rest = line.partition(" ")
            if word in ("OK", "WRONG", "ACCEPTED"):
                case, _, detail = rest.partition(" ")
                loads.setdefault(case, word if word != "WRONG" else f"WRONG: load raised {detail}, not ConfigError")
            elif word == "STEPPING":
                stepping = rest
            elif word == "STEPPED":
                case, _, outcome = rest.partition(" ")
                steps[case] = outcome
                stepping = None
            elif word == "DONE":
                finished = True
        if finished:
            break
        death = "timed out" if code is None else f"exit code {code}"
        unloaded = [case for case in pending if case not in loads]
        if unloaded:  # died while loading: blame the first case without a line
            loads[unloaded[0]] = f"CRASH: the interpreter died loading it ({death})"
        elif stepping is not None:
            steps[stepping] = f"crashed the interpreter ({death})"
        else:
            break
        pending = [case for case in pending if case not in loads or (loads[case] == "ACCEPTED" and case not in steps)]
        if not pending:
            break
    outcomes = {}
    for case in cases:
        load = loads.get(case, "NOT RUN (too many crashes before it)")
        if load == "ACCEPTED":
            load = f"ACCEPTED: load did not raise ConfigError; stepping it 3 times: {steps.get(case, 'not reached')}"
        outcomes[case] = load
    return outcomes


_CACHE: dict[str, dict[str, str]] = {}


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    def get(key: str) -> dict[str, str]:
        if key not in _CACHE:
            _CACHE[key] = _outcomes(key, tmp_path_factory.mktemp(key))
        return _CACHE[key]

    return get


CASES = [pytest.param(key, case, id=f"{key}-{case}") for key in crafted.SCENES for case in crafted.case_names(key)]


@pytest.mark.parametrize("key, case", CASES)
def test_crafted_checkpoint_is_rejected(outcomes, key, case):
    outcome = outcomes(key)[case]
    assert outcome == "OK", f"{crafted.SCENES[key][0]}.load({case}): {outcome}"


@pytest.mark.parametrize("key", list(crafted.SCENES))
def test_the_table_covers_every_state_array(key):
    scene = getattr(scenes, crafted.SCENES[key][0])(**crafted.SCENES[key][1])
    fields = [f.name for f in dataclasses.fields(scene.state)]
    assert list(crafted.fields_of(key)) == fields
    for name, field in crafted.fields_of(key).items():
        array = getattr(scene.state, name)
        assert field.empty == (array.size == 0), name
        assert (field.kind == "float") == (array.dtype.kind == "f"), name


@pytest.mark.parametrize("key", list(crafted.SCENES))
def test_the_unmodified_checkpoint_loads_and_resumes(tmp_path, key):
    scene = _scene(key)
    path = tmp_path / "base.npz"
    scene.save(path)
    again = type(scene).load(path)
    assert again.state_digest() == scene.state_digest()
    assert (again.time, again.steps) == (scene.time, scene.steps)
    for _ in range(3):
        scene.step(crafted.DT)
        again.step(crafted.DT)
    assert again.state_digest() == scene.state_digest()


def test_a_rewritten_copy_of_a_valid_checkpoint_is_still_valid(tmp_path):
    """The crafting itself (np.load, then np.savez of the same arrays) keeps a checkpoint valid,
    so a rejected crafted file is rejected for its mutation."""
    import numpy as np

    scene = _scene("cradle_rk4")
    scene.save(tmp_path / "base.npz")
    with np.load(tmp_path / "base.npz", allow_pickle=False) as archive:
        contents = {name: archive[name] for name in archive.files}
    with open(tmp_path / "copy.npz", "wb") as stream:
        np.savez(stream, **contents)
    assert scenes.NewtonsCradle.load(tmp_path / "copy.npz").state_digest() == scene.state_digest()

