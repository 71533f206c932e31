"""Every Python example in the docs runs as written, at 1 and at 2 threads (so the pages stay true).

The pages are README.md, docs/*.md and docs/physics/*.md, except docs/viewer.md, whose examples
need the viewer's extras and an OpenGL context and belong with the viewer's tests.
NUMBA_NUM_THREADS is fixed when Numba starts, so each page runs once per thread count in a fresh
interpreter (tests/_threads.py), all its blocks in one process, each block in a namespace of its
own.
"""

import json
import re
import subprocess
from pathlib import Path

import pytest

from _threads import output_with_threads

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs" / "physics").glob("*.md"))]
PAGES = [page for page in PAGES if page.name != "viewer.md"]


def blocks(page: Path) -> list[str]:
    """The ```python blocks of a page, in order."""
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)


EXAMPLES = {page.relative_to(ROOT).as_posix(): blocks(page) for page in PAGES if blocks(page)}

# Runs each block with its own globals and captures what it prints; after each block it
# records Numba's thread count, so a block that changes it and does not restore it is caught
# (the blocks after it would no longer run at the thread count under test).
RUNNER = """
import contextlib, io, json, sys
import numba
results = []
for number, source in enumerate(json.loads(sys.argv[1])):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(source, f"{sys.argv[2]} block {number}", "exec"), {"__name__": "__docs__"})
    results.append({"out": out.getvalue(), "threads": numba.get_num_threads()})
print(json.dumps(results))
"""


def test_the_pages_with_examples():
    # The API page has an example per scene and the README its quick start.
    assert "README.md" in EXAMPLES
    text = "\n".join(EXAMPLES["docs/api.md"])
    for scene in ("Granular(", "NewtonsCradle(", "Cloth("):
        assert scene in text


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("page", sorted(EXAMPLES))
def test_examples_run(page, threads):
    script = f"import sys; sys.argv[1:] = {[json.dumps(EXAMPLES[page]), page]!r}\n{RUNNER}"
    try:
        results = json.loads(output_with_threads(script, threads).splitlines()[-1])
    except subprocess.CalledProcessError as error:
        pytest.fail(f"{page} at {threads} thread(s):\n{error.stderr}")
    assert len(results) == len(EXAMPLES[page])
    for number, result in enumerate(results):
        assert result["out"].strip(), f"{page} block {number} prints nothing"  # every example shows its result
        assert result["threads"] == threads, f"{page} block {number} leaves Numba at {result['threads']} threads"
