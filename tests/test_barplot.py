"""The discrete posterior's bar chart (``choiceset._barplot``): geometry, determinism, errors."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from choiceset import NumericalError, ShapeError
from choiceset._barplot import BAR_COLOR, DPI, bar_chart_png, bar_chart_svg, write_bar_chart

SVG = "{http://www.w3.org/2000/svg}"


def _bars(svg: str) -> list[ET.Element]:
    root = ET.fromstring(svg)
    return [r for r in root.iter(f"{SVG}rect") if r.get("fill") == BAR_COLOR]


def test_svg_bars_are_proportional_to_the_probabilities():
    p = np.array([0.1, 0.0, 0.6, 0.3])
    svg = bar_chart_svg(p, "hypothesis", "posterior probability")
    bars = _bars(svg)
    assert len(bars) == 4
    heights = np.array([float(b.get("height")) for b in bars])
    bottoms = {round(float(b.get("y")) + float(b.get("height")), 2) for b in bars}
    assert len(bottoms) == 1  # one baseline
    np.testing.assert_allclose(heights / heights.max(), p / p.max(), atol=1e-3)
    xs = [float(b.get("x")) for b in bars]
    assert xs == sorted(xs)  # hypothesis i is the i-th bar from the left
    assert "posterior probability" in svg and "hypothesis" in svg


def test_png_has_the_figure_size_and_the_bars_where_the_svg_has_them():
    p = np.array([1.0, 0.0, 0.5])
    png = bar_chart_png(p, "hypothesis (weights on a, b)", "posterior probability")
    img = Image.open(io.BytesIO(png)).convert("RGB")
    assert img.size == (round(4.0 * DPI), round(3.2 * DPI))
    orange = tuple(int(BAR_COLOR[i : i + 2], 16) for i in (1, 3, 5))
    bars = _bars(bar_chart_svg(p, "x", "y"))
    for b, v in zip(bars, p, strict=True):
        x = round(float(b.get("x")) + float(b.get("width")) / 2)
        bottom = float(b.get("y")) + float(b.get("height"))
        column = np.array([img.getpixel((x, y)) for y in range(img.size[1])])
        filled = np.flatnonzero(np.all(column == orange, axis=1))
        if v == 0:
            assert filled.size == 0
        else:
            assert abs(filled.size - float(b.get("height"))) <= 2
            assert abs(filled.max() - bottom) <= 2


def test_the_same_numbers_give_the_same_files(tmp_path):
    p = np.array([0.2, 0.8])
    a = write_bar_chart(p, "x", "y", tmp_path / "a")
    b = write_bar_chart(p, "x", "y", tmp_path / "b")
    assert [x.suffix for x in a] == [".png", ".svg"]
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes()


def test_many_hypotheses_get_a_wider_figure_and_every_bar_its_label():
    p = np.full(40, 1 / 40)
    svg = bar_chart_svg(p, "x", "y")
    root = ET.fromstring(svg)
    assert len(_bars(svg)) == 40
    labels = [t.text for t in root.iter(f"{SVG}text") if t.text and t.text.isdigit()]
    assert labels == [str(i) for i in range(40)]
    assert float(root.get("width")) == round((0.5 * 40 + 2) * DPI)


def test_labels_are_escaped():
    svg = bar_chart_svg([1.0], "a < b & c", "y")
    ET.fromstring(svg)  # still well-formed XML
    assert "a &lt; b &amp; c" in svg


@pytest.mark.parametrize(
    ("values", "error"),
    [([0.5, np.nan], NumericalError), ([[0.5, 0.5]], ShapeError), ([], ShapeError)],
)
def test_bad_values_are_refused(values, error):
    with pytest.raises(error):
        bar_chart_svg(values, "x", "y")
    with pytest.raises(error):
        bar_chart_png(values, "x", "y")
