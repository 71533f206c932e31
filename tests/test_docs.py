"""The Python examples in docs/api.md run as written (so the API page stays true)."""

import re
from pathlib import Path

import pytest

API_PAGE = Path(__file__).resolve().parent.parent / "docs" / "api.md"
BLOCKS = re.findall(r"```python\n(.*?)```", API_PAGE.read_text(), flags=re.S)


def test_the_page_has_an_example_per_scene():
    text = "\n".join(BLOCKS)
    for scene in ("Granular(", "NewtonsCradle(", "Cloth("):
        assert scene in text


@pytest.mark.parametrize("number", range(len(BLOCKS)))
def test_api_example_runs(number, capsys):
    exec(compile(BLOCKS[number], f"docs/api.md block {number}", "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip()  # every example prints what it shows
