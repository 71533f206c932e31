"""Every Python example in the docs runs as written (so the pages stay true).

README.md, docs/*.md and docs/physics/*.md run at 1 and at 2 threads: NUMBA_NUM_THREADS is
fixed when Numba starts, so each page runs once per thread count in a fresh interpreter
(tests/_threads.py), all its blocks in one process, each block in a namespace of its own, in a
scratch folder (the examples may write files).  docs/viewer.md's examples run in this process,
with the viewer's extras.
"""

import json
import re
import subprocess
from pathlib import Path

import pytest

from _threads import output_with_threads

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _blocks(page: Path) -> list[str]:
    """The ```python blocks of a page, in order."""
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)


PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md")), *sorted((DOCS / "physics").glob("*.md"))]
EXAMPLES = {page.relative_to(ROOT).as_posix(): _blocks(page) for page in PAGES
            if page.name != "viewer.md" and _blocks(page)}
VIEWER_BLOCKS = _blocks(DOCS / "viewer.md")

# Runs each block with its own globals and captures what it prints; after each block it
# records Numba's thread count, so a block that changes it and does not restore it is caught
# (the blocks after it would no longer run at the thread count under test).
RUNNER = """
import contextlib, io, json, os, sys
import numba
blocks, label, folder = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
os.chdir(folder)
results = []
for number, source in enumerate(blocks):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(source, f"{label} block {number}", "exec"), {"__name__": "__docs__"})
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
def test_examples_run(page, threads, tmp_path):
    if any("import viewer" in block for block in EXAMPLES[page]):
        pytest.importorskip("moderngl")
    arguments = [json.dumps(EXAMPLES[page]), page, str(tmp_path)]
    script = f"import sys; sys.argv[1:] = {arguments!r}\n{RUNNER}"
    try:
        results = json.loads(output_with_threads(script, threads).splitlines()[-1])
    except subprocess.CalledProcessError as error:
        pytest.fail(f"{page} at {threads} thread(s):\n{error.stderr}")
    assert len(results) == len(EXAMPLES[page])
    for number, result in enumerate(results):
        assert result["out"].strip(), f"{page} block {number} prints nothing"  # every example shows its result
        assert result["threads"] == threads, f"{page} block {number} leaves Numba at {result['threads']} threads"


def test_the_viewer_page_shows_each_rendering_function():
    text = "\n".join(VIEWER_BLOCKS)
    for call in ("viewer.render(", "viewer.save_animation(", "viewer.animate(", "viewer.Camera("):
        assert call in text


@pytest.mark.parametrize("number", range(len(VIEWER_BLOCKS)))
def test_viewer_example_runs(number, capsys, tmp_path, monkeypatch):
    pytest.importorskip("moderngl")
    monkeypatch.chdir(tmp_path)  # the examples write their files into the working directory
    exec(compile(VIEWER_BLOCKS[number], f"docs/viewer.md block {number}", "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip()  # every example prints what it shows
