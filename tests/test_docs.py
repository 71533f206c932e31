"""The Python examples in docs/api.md and docs/viewer.md run as written (so the pages stay true)."""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _blocks(page: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)


API_BLOCKS = _blocks("api.md")
VIEWER_BLOCKS = _blocks("viewer.md")


def test_the_page_has_an_example_per_scene():
    text = "\n".join(API_BLOCKS)
    for scene in ("Granular(", "NewtonsCradle(", "Cloth("):
        assert scene in text


def test_the_viewer_page_shows_each_rendering_function():
    text = "\n".join(VIEWER_BLOCKS)
    for call in ("viewer.render(", "viewer.save_animation(", "viewer.animate(", "viewer.Camera("):
        assert call in text


def _run(block: str, label: str, capsys) -> None:
    exec(compile(block, label, "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip()  # every example prints what it shows


@pytest.mark.parametrize("number", range(len(API_BLOCKS)))
def test_api_example_runs(number, capsys):
    _run(API_BLOCKS[number], f"docs/api.md block {number}", capsys)


@pytest.mark.parametrize("number", range(len(VIEWER_BLOCKS)))
def test_viewer_example_runs(number, capsys, tmp_path, monkeypatch):
    pytest.importorskip("moderngl")
    monkeypatch.chdir(tmp_path)  # the examples write their files into the working directory
    _run(VIEWER_BLOCKS[number], f"docs/viewer.md block {number}", capsys)
