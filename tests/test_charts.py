"""Every chart script in bench/ runs on --quick settings and writes non-empty PNGs."""

import importlib

import matplotlib
import pytest

matplotlib.use("Agg")

# module -> (name of its output constant, whether it names a folder or one file)
CHARTS = {"chart_integrators": ("IMAGES", "folder"), "chart_broadphase": ("OUTPUT", "file"),
          "chart_cradle": ("OUTPUT", "file"), "chart_cloth": ("IMAGES", "folder"),
          "chart_granular": ("OUT", "folder")}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("name", sorted(CHARTS))
def test_chart_quick_writes_png(name, tmp_path, monkeypatch):
    module = importlib.import_module(f"bench.{name}")
    constant, kind = CHARTS[name]
    target = tmp_path if kind == "folder" else tmp_path / getattr(module, constant).name
    monkeypatch.setattr(module, constant, target)
    module.main(quick=True)
    images = list(tmp_path.glob("*.png"))
    assert images, f"{name} wrote no PNG"
    for image in images:
        data = image.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5000, image.name
