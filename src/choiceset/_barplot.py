"""A bar chart of a discrete posterior as PNG and SVG files (private), without matplotlib.

``choiceset learn`` draws one bar chart per learner. matplotlib costs about 0.4 s to import
and 0.15 s to draw and save such a chart, a quarter to a third of a discrete ``learn`` on the
shipped tasks; this module draws the same chart (bars of the posterior probability per
hypothesis on a fixed [0, 1] axis, light horizontal grid lines, the axis labels) with Pillow
(about 0.05 s to import) for the PNG and as plain SVG text. Both files depend only on the
numbers and labels (no date, no random ids).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from ._errors import NumericalError, ShapeError

#: The bars' colour (Ours' orange, as in the experiment figures).
BAR_COLOR = "#d95f02"
_GRID = "#dddddd"
_AXIS = "#444444"
_TEXT = "#222222"
#: Pixels per inch of the PNG (and of the SVG's user units).
DPI = 130
#: Points of the tick labels and the axis labels.
_TICK_PT, _LABEL_PT = 8.0, 9.0
_Y_TICKS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def _check(probs: Any) -> np.ndarray:
    p = np.asarray(probs, dtype=np.float64)
    if p.ndim != 1 or p.size == 0:
        raise ShapeError(f"a bar chart needs a non-empty 1-D array of values, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise NumericalError("a bar chart's values must be finite (a NaN or inf was given)")
    return p


def _px(points: float) -> int:
    return max(1, round(points * DPI / 72.0))


class _Layout:
    """The chart's geometry in pixels (the same for the PNG and the SVG)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.width = round(max(4.0, 0.5 * n + 2.0) * DPI)
        self.height = round(3.2 * DPI)
        self.left, self.right = _px(40), _px(8)
        self.top, self.bottom = _px(12), _px(34)
        self.plot_w = self.width - self.left - self.right
        self.plot_h = self.height - self.top - self.bottom
        self.slot = self.plot_w / n  # the width grows with n: every bar keeps its label

    def y(self, v: float) -> float:
        return self.top + self.plot_h * (1.0 - min(max(v, 0.0), 1.0))

    def bar(self, i: int, v: float) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of bar ``i`` (80 % of its slot)."""
        x0 = self.left + self.slot * (i + 0.1)
        return x0, self.y(v), x0 + 0.8 * self.slot, self.y(0.0)

    def center(self, i: int) -> float:
        return self.left + self.slot * (i + 0.5)


def bar_chart_svg(probs: Any, xlabel: str, ylabel: str) -> str:
    """The SVG document of the bar chart of ``probs`` (values in [0, 1], clipped to it)."""
    p = _check(probs)
    lay = _Layout(p.size)
    tick, label = _px(_TICK_PT), _px(_LABEL_PT)
    out = [
        '<?xml version="1.0" encoding="utf-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{lay.width}" height="{lay.height}" '
        f'viewBox="0 0 {lay.width} {lay.height}" '
        'font-family="DejaVu Sans, Helvetica, Arial, sans-serif">',
        f'<rect width="{lay.width}" height="{lay.height}" fill="#ffffff"/>',
    ]
    x1 = lay.left + lay.plot_w
    for v in _Y_TICKS:
        y = lay.y(v)
        out.append(f'<line x1="{lay.left}" y1="{y:.2f}" x2="{x1}" y2="{y:.2f}" stroke="{_GRID}"/>')
        out.append(
            f'<text x="{lay.left - _px(3)}" y="{y:.2f}" font-size="{tick}" fill="{_TEXT}" '
            f'text-anchor="end" dominant-baseline="middle">{v:.1f}</text>'
        )
    for i, v in enumerate(p.tolist()):
        b0, b1, b2, b3 = lay.bar(i, v)
        out.append(
            f'<rect x="{b0:.2f}" y="{b1:.2f}" width="{b2 - b0:.2f}" height="{b3 - b1:.2f}" '
            f'fill="{BAR_COLOR}"><title>{i}: {v:.4g}</title></rect>'
        )
        out.append(
            f'<text x="{lay.center(i):.2f}" y="{lay.y(0.0) + _px(3) + tick}" '
            f'font-size="{tick}" fill="{_TEXT}" text-anchor="middle">{i}</text>'
        )
    y0 = lay.y(0.0)
    out.append(f'<path d="M{lay.left},{lay.top} V{y0:.2f} H{x1}" fill="none" stroke="{_AXIS}"/>')
    out.append(
        f'<text x="{lay.left + lay.plot_w / 2:.2f}" y="{lay.height - _px(6)}" '
        f'font-size="{label}" fill="{_TEXT}" text-anchor="middle">{escape(xlabel)}</text>'
    )
    cy = lay.top + lay.plot_h / 2
    out.append(
        f'<text x="{_px(10)}" y="{cy:.2f}" font-size="{label}" fill="{_TEXT}" '
        f'text-anchor="middle" transform="rotate(-90 {_px(10)} {cy:.2f})">'
        f"{escape(ylabel)}</text>"
    )
    out.append("</svg>")
    return "\n".join(out) + "\n"


def bar_chart_png(probs: Any, xlabel: str, ylabel: str) -> bytes:
    """The PNG bytes of the bar chart of ``probs`` (the SVG's geometry, drawn by Pillow)."""
    import io

    from PIL import Image, ImageDraw, ImageFont

    p = _check(probs)
    lay = _Layout(p.size)
    img = Image.new("RGB", (lay.width, lay.height), "white")
    draw = ImageDraw.Draw(img)
    tick_font = ImageFont.load_default(size=_px(_TICK_PT))
    x1 = lay.left + lay.plot_w
    for v in _Y_TICKS:
        y = round(lay.y(v))
        draw.line([(lay.left, y), (x1, y)], fill=_GRID, width=1)
        draw.text((lay.left - _px(3), y), f"{v:.1f}", fill=_TEXT, font=tick_font, anchor="rm")
    for i, v in enumerate(p.tolist()):
        b0, b1, b2, b3 = lay.bar(i, v)
        if b3 - b1 >= 0.5:
            draw.rectangle([round(b0), round(b1), round(b2) - 1, round(b3)], fill=BAR_COLOR)
        draw.text(
            (lay.center(i), lay.y(0.0) + _px(3)), str(i), fill=_TEXT, font=tick_font,
            anchor="mt",
        )  # fmt: skip
    y0 = round(lay.y(0.0))
    draw.line([(lay.left, lay.top), (lay.left, y0), (x1, y0)], fill=_AXIS, width=1)
    label_font = _fitting_font(ImageFont, xlabel, _px(_LABEL_PT), lay.plot_w)
    draw.text(
        (lay.left + lay.plot_w / 2, lay.height - _px(6)), xlabel, fill=_TEXT, font=label_font,
        anchor="ms",
    )  # fmt: skip
    ylab_font = _fitting_font(ImageFont, ylabel, _px(_LABEL_PT), lay.plot_h)
    box = ylab_font.getbbox(ylabel)
    side = Image.new("RGB", (box[2] - box[0] + 4, box[3] - box[1] + 4), "white")
    ImageDraw.Draw(side).text((2 - box[0], 2 - box[1]), ylabel, fill=_TEXT, font=ylab_font)
    side = side.rotate(90, expand=True)
    img.paste(side, (_px(10) - side.width // 2, round(lay.top + lay.plot_h / 2 - side.height / 2)))
    buf = io.BytesIO()
    img.save(buf, format="PNG", dpi=(DPI, DPI))
    return buf.getvalue()


def _fitting_font(image_font: Any, text: str, size: int, width: float) -> Any:
    """The default font at ``size`` pixels, smaller if ``text`` would be wider than ``width``."""
    font = image_font.load_default(size=size)
    length = font.getlength(text)
    if length > width > 0:
        font = image_font.load_default(size=max(6, math.floor(size * width / length)))
    return font


def write_bar_chart(probs: Any, xlabel: str, ylabel: str, stem: Path) -> list[Path]:
    """``stem``.png and ``stem``.svg of the bar chart of ``probs``; returns their paths."""
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    paths[0].write_bytes(bar_chart_png(probs, xlabel, ylabel))
    paths[1].write_text(bar_chart_svg(probs, xlabel, ylabel), encoding="utf-8")
    return paths
