"""What is drawn over the rendered panels: labels, the strip chart, its cursor, a clock.

Everything costly (text, the chart) is drawn once with matplotlib's Agg
backend into arrays; each frame then only copies and blends pixels.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from sim.metrics import rms

RUN_COLOURS = ("#555555", "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd")
"""Colour of each run (strip-chart line, panel-label swatch), in panel order."""
_DPI = 100.0
_CHARS = "0123456789.- =ts"


@dataclasses.dataclass(frozen=True)
class Stamp:
    """A small image to blend onto frames.

    Attributes:
        rgb: colour, shape (h, w, 3), float in [0, 255].
        alpha: opacity, shape (h, w, 1), float in [0, 1].
    """

    rgb: np.ndarray
    alpha: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width), pixels."""
        return self.rgb.shape[0], self.rgb.shape[1]

    def blend(self, frame: np.ndarray, *, x: int, y: int) -> None:
        """Blend onto ``frame`` (H, W, 3) uint8 in place, top-left corner at (``x``, ``y``).

        Whatever falls outside the frame is dropped.
        """
        h, w = self.shape
        y0, x0 = max(y, 0), max(x, 0)
        y1, x1 = min(y + h, frame.shape[0]), min(x + w, frame.shape[1])
        if y1 <= y0 or x1 <= x0:
            return
        rgb = self.rgb[y0 - y : y1 - y, x0 - x : x1 - x]
        alpha = self.alpha[y0 - y : y1 - y, x0 - x : x1 - x]
        region = frame[y0:y1, x0:x1]
        region[:] = (rgb * alpha + region * (1.0 - alpha) + 0.5).astype(np.uint8)


def _canvas(width_px: int, height_px: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / _DPI, height_px / _DPI), dpi=_DPI)
    return fig, FigureCanvasAgg(fig)


def _rgb(colour: str) -> np.ndarray:
    from matplotlib.colors import to_rgb

    return np.array(to_rgb(colour), dtype=np.float32) * 255.0


def _text_alpha(
    text: str, *, font_px: float, monospace: bool = False, crop: bool = True
) -> np.ndarray:
    """Coverage of ``text`` rendered on a transparent canvas, shape (h, w), 0-1.

    Uncropped, the canvas size and the text's baseline depend only on
    ``font_px`` and ``len(text)``, so single characters line up.
    """
    fig, canvas = _canvas(int(font_px * (len(text) + 2)), int(font_px * 2.5))
    fig.patch.set_alpha(0.0)
    fig.text(
        font_px / 2 / fig.bbox.width,
        0.3,
        text,
        fontsize=font_px * 72.0 / _DPI,
        color="white",
        va="baseline",
        ha="left",
        family="monospace" if monospace else "sans-serif",
    )
    canvas.draw()
    alpha = np.asarray(canvas.buffer_rgba())[..., 3].astype(np.float32) / 255.0
    if not crop:
        return alpha
    rows, cols = np.flatnonzero(alpha.any(axis=1)), np.flatnonzero(alpha.any(axis=0))
    if not len(rows):
        return np.zeros((max(int(font_px), 1), max(int(font_px / 2), 1)), np.float32)
    return alpha[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]


def label_stamp(
    text: str,
    *,
    font_px: float = 15.0,
    swatch: str | None = None,
    colour: str = "white",
    box: str = "black",
    box_alpha: float = 0.55,
) -> Stamp:
    """A one-line label on a translucent box, optionally after a coloured square.

    Args:
        text: the label.
        font_px: font size, pixels.
        swatch: colour of a square before the text (the run's chart colour), or none.
        colour: text colour (any matplotlib colour).
        box: box colour.
        box_alpha: box opacity, 0-1.

    Returns:
        The label as a :class:`Stamp`.
    """
    glyphs = _text_alpha(text, font_px=font_px, monospace=False)
    pad = max(int(font_px * 0.4), 2)
    side = round(font_px * 0.8) if swatch else 0
    gap = pad if swatch else 0
    h = max(glyphs.shape[0], side) + 2 * pad
    w = pad + side + gap + glyphs.shape[1] + pad
    rgb = np.empty((h, w, 3), np.float32)
    rgb[:] = _rgb(box)
    alpha = np.full((h, w, 1), box_alpha, np.float32)
    if swatch:
        top = (h - side) // 2
        rgb[top : top + side, pad : pad + side] = _rgb(swatch)
        alpha[top : top + side, pad : pad + side] = 1.0
    x0, y0 = pad + side + gap, (h - glyphs.shape[0]) // 2
    cover = glyphs[..., None]
    region = (slice(y0, y0 + glyphs.shape[0]), slice(x0, x0 + glyphs.shape[1]))
    rgb[region] = _rgb(colour) * cover + rgb[region] * (1.0 - cover)
    alpha[region] = cover + alpha[region] * (1.0 - cover)
    return Stamp(rgb=rgb, alpha=alpha)


class Clock:
    """A time readout (``t = 3.40 s``) assembled from pre-rendered fixed-width glyphs.

    Args:
        font_px: font size, pixels.
    """

    def __init__(self, *, font_px: float = 14.0) -> None:
        full = {c: _text_alpha(c, font_px=font_px, monospace=True, crop=False) for c in _CHARS}
        ink = np.maximum.reduce(list(full.values()))  # one crop for all: baselines line up
        rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
        crop = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 2))  # +1 px spacing
        self._cells = {c: a[crop] for c, a in full.items()}

    def stamp(self, t: float) -> Stamp:
        """The readout for time ``t``, s, on a translucent dark box."""
        text = f"t = {t:.2f} s"
        cover = np.hstack([self._cells.get(c, self._cells[" "]) for c in text])[..., None]
        pad = 4
        h, w = cover.shape[0] + 2 * pad, cover.shape[1] + 2 * pad
        alpha = np.full((h, w, 1), 0.8, np.float32)
        rgb = np.zeros((h, w, 3), np.float32)
        rgb[pad:-pad, pad:-pad] = 255.0 * cover
        alpha[pad:-pad, pad:-pad] = cover + alpha[pad:-pad, pad:-pad] * (1.0 - cover)
        return Stamp(rgb=rgb, alpha=alpha)


@dataclasses.dataclass(frozen=True)
class StripChart:
    """A pre-drawn chart of body acceleration against time, and where its cursor goes.

    Attributes:
        image: the chart, shape (height, width, 3), uint8.
        x0: pixel column of ``t = 0``.
        x1: pixel column of ``t = t_end``.
        t_end: time at the right edge of the plot, s.
        rows: first and last pixel row of the plot area (the cursor's span).
        side: first column of the free column right of the plot (the legend's),
            or ``None`` when the legend sits inside the plot.
    """

    image: np.ndarray
    x0: float
    x1: float
    t_end: float
    rows: tuple[int, int]
    side: int | None = None

    def column(self, t: float) -> int:
        """Pixel column of time ``t``, s."""
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 0.0
        return round(self.x0 + frac * (self.x1 - self.x0))

    def draw(self, out: np.ndarray, t: float) -> None:
        """Copy the chart into ``out`` (same shape) with the cursor at time ``t``."""
        out[:] = self.image
        col = self.column(t)
        r0, r1 = self.rows
        out[r0 : r1 + 1, max(col - 1, 0) : col + 1] = (200, 20, 20)


def strip_chart(
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    *,
    width: int,
    height: int,
    t_end: float,
    settle: float = 0.0,
    colours: Sequence[str] = RUN_COLOURS,
) -> StripChart:
    """Draw the body acceleration of each run once, its RMS in the legend.

    Args:
        series: ``(label, t, body_acc)`` per run; ``t`` and ``body_acc`` shape (N,), s and m/s^2.
        width: chart width, pixels.
        height: chart height, pixels.
        t_end: time at the right edge, s.
        settle: the RMS in the legend is over ``settle <= t <= t_end``, s.
        colours: line colour of each run.

    Returns:
        The :class:`StripChart`.
    """
    fig, canvas = _canvas(width, height)
    fig.patch.set_facecolor("white")
    font = max(min(height / 18.0, 10.0), 6.0)
    legend_outside = width >= 640
    left, bottom, top = 62.0, font * 3.4, 8.0
    right = font * 20.0 if legend_outside else 10.0
    ax = fig.add_axes(
        (left / width, bottom / height, 1 - (left + right) / width, 1 - (bottom + top) / height)
    )
    window = settle if 0.0 < settle < t_end else 0.0
    for (label, t, acc), colour in zip(series, colours, strict=False):
        keep = t <= t_end
        steady = keep & (t >= window)
        value = float(rms(acc[steady])) if steady.any() else float("nan")
        ax.plot(t[keep], acc[keep], color=colour, lw=1.0, label=f"{label}: {value:.2f}")
    ax.set_xlim(0.0, t_end)
    ax.set_xlabel("time [s]", fontsize=font, labelpad=1)
    ax.set_ylabel("body acc. [m/s²]", fontsize=font, labelpad=2)
    ax.tick_params(labelsize=font, pad=1.5)
    ax.grid(alpha=0.3)
    title = f"RMS [m/s²], t ≥ {window:g} s" if window > 0 else "RMS [m/s²]"
    if legend_outside:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=font,
                  title=title, title_fontsize=font, frameon=False)  # fmt: skip
    else:
        ax.legend(loc="upper right", fontsize=font * 0.9, title=title,
                  title_fontsize=font * 0.9, framealpha=0.8)  # fmt: skip
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    box = ax.bbox
    return StripChart(
        image=image,
        x0=float(box.x0),
        x1=float(box.x1),
        t_end=float(t_end),
        rows=(int(np.ceil(height - box.y1)), int(np.floor(height - box.y0)) - 1),
        side=int(np.ceil(box.x1)) + 1 if legend_outside else None,
    )
