"""``python -m physim``: the demo table and the argument handling."""

import re
import subprocess
import sys

import pytest

from physim.__main__ import main
from physim.integrators import METHODS


def test_demo_prints_every_method_for_every_problem(capsys):
    assert main(["demo", "--periods", "0.5"]) == 0
    text = capsys.readouterr().out
    tables = text.split("\n\n")[1:4]
    assert len(tables) == 3
    for table in tables:
        rows = {m.group(1): [float(value) for value in m.group(2, 3, 4, 5)]
                for m in re.finditer(r"^  (\w+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$", table, re.MULTILINE)
                if m.group(1) in METHODS}
        assert set(rows) == set(METHODS)
        # RK4 is the most accurate method at equal dt on each problem; explicit Euler gains energy.
        assert rows["rk4"][1] == min(row[1] for row in rows.values())
        assert rows["euler"][2] > 0 and all(row[3] > 0 for row in rows.values())


def test_help_and_bad_arguments():
    completed = subprocess.run([sys.executable, "-m", "physim", "--help"], capture_output=True, text=True)
    assert completed.returncode == 0 and "demo" in completed.stdout
    with pytest.raises(SystemExit) as info:
        main(["demo", "--periods", "-1"])
    assert info.value.code == 2
    with pytest.raises(SystemExit):
        main(["nonsense"])
    assert main([]) == 2
