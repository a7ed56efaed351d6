"""Figure plumbing: a thread-safe matplotlib figure, grey-print style, SVG/PNG output.

Only the object API is used (:class:`matplotlib.figure.Figure` rendered by the Agg
or SVG canvas chosen by ``savefig``), never :mod:`matplotlib.pyplot`: pyplot keeps
global figure state and is not safe under the server's thread pool.

Output is deterministic: SVG ids are salted with a fixed string
(``svg.hashsalt``), the date is left out of the metadata, and text is written as
``<text>`` elements (``svg.fonttype = "none"``) so that titles and axis labels are
searchable and accessible. Each SVG gets a ``<title>`` and a ``<desc>`` element
as the first children of the root, which screen readers and browsers show.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from functools import lru_cache
from xml.sax.saxutils import escape

import matplotlib
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from app.plots.formats import FORMATS, Format

# Process-wide, idempotent settings read by the SVG backend at save time. They are
# set once at import, before any thread renders, and never changed afterwards.
matplotlib.rcParams["svg.hashsalt"] = "valve-life"
matplotlib.rcParams["svg.fonttype"] = "none"

FIGSIZE = (5.0, 3.75)
"""Default figure size. [inch]"""
DPI = 160
"""Resolution of PNG output (800 px wide). [dot/inch]"""
ROW_HEIGHT = 2.5
"""Height of each axes of a figure with stacked axes. [inch]"""
PHONE_WIDTH_PX = 360
"""The width a picture must stay readable at (a phone's column). [px]"""
MIN_TEXT_PX = 10
"""The least height of any text of a picture drawn :data:`PHONE_WIDTH_PX`
wide. [px]"""

# Grey-print palette: every series differs by line style and marker as well as
# by grey level, so a black-and-white print keeps them apart.
INK = "0.0"
MID = "0.4"
LIGHT = "0.6"
BAND = "0.88"
STYLES: tuple[dict[str, object], ...] = (
    {"color": INK, "linestyle": "-", "marker": "o"},
    {"color": MID, "linestyle": "--", "marker": "s"},
    {"color": INK, "linestyle": "-.", "marker": "^"},
    {"color": LIGHT, "linestyle": ":", "marker": "D"},
    {"color": MID, "linestyle": (0, (5, 1, 1, 1, 1, 1)), "marker": "v"},
)


def style(i: int) -> dict[str, object]:
    """Line style ``i`` (cycled): colour, linestyle and marker."""
    return dict(STYLES[i % len(STYLES)])


REPLACEMENT = "\ufffd"
_XML_INVALID = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_safe(text: str) -> str:
    """``text`` with every character XML 1.0 forbids replaced by U+FFFD."""
    return _XML_INVALID.sub(REPLACEMENT, text)


@lru_cache(maxsize=1)
def _glyphs() -> frozenset[int]:
    """Code points the default font draws (DejaVu Sans, shipped with matplotlib)."""
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font

    path = font_manager.findfont(
        font_manager.FontProperties(), fallback_to_default=True
    )
    return frozenset(FT2Font(path).get_charmap())


def plain(text: str) -> str:
    """User text made safe and literal for matplotlib.

    No mathtext from ``$``; a character the font cannot draw becomes U+FFFD, so
    matplotlib never warns about a missing glyph (``warnings.catch_warnings`` is
    not thread-safe, so the warning is avoided rather than silenced); and the
    result is valid in XML, for the SVG.
    """
    glyphs = _glyphs()
    safe = "".join(
        c if ord(c) in glyphs or c in "\n " else REPLACEMENT for c in xml_safe(text)
    )
    return safe.replace("\\", "\\\\").replace("$", r"\$")


def new_figure(nrows: int = 1, *, sharex: bool = False) -> tuple[Figure, list[Axes]]:
    """A figure with ``nrows`` stacked axes, constrained layout, light grid."""
    height = FIGSIZE[1] if nrows == 1 else ROW_HEIGHT * nrows
    fig = Figure(figsize=(FIGSIZE[0], height), dpi=DPI, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    out: list[Axes] = []
    for ax in axes:
        ax.grid(True, color="0.85", linewidth=0.6)
        ax.set_axisbelow(True)
        out.append(ax)
    return fig, out


def _svg_with_title(svg: bytes, title: str, description: str) -> bytes:
    text = svg.decode("utf-8")
    match = re.search(r"<svg\b[^>]*>", text)
    if match is None:  # pragma: no cover - matplotlib always writes the root
        raise RuntimeError("matplotlib wrote an SVG without a root element")
    title, description = xml_safe(title), xml_safe(description)
    head = f"\n <title>{escape(title)}</title>\n <desc>{escape(description)}</desc>"
    return (text[: match.end()] + head + text[match.end() :]).encode("utf-8")


def to_bytes(fig: Figure, fmt: Format, *, title: str, description: str = "") -> bytes:
    """Render ``fig`` as SVG or PNG bytes.

    Parameters
    ----------
    fig : Figure
        The figure (discarded afterwards).
    fmt : {"svg", "png"}
        Output format.
    title : str
        Accessible title (the SVG ``<title>``; PNG ``Title`` metadata).
    description : str, optional
        Accessible description (the SVG ``<desc>``; PNG ``Description``).
    """
    readable(fig)
    buf = io.BytesIO()
    if fmt == "svg":
        fig.savefig(buf, format="svg", metadata={"Date": None})
        return _svg_with_title(buf.getvalue(), title, description)
    if fmt == "png":
        fig.savefig(
            buf,
            format="png",
            dpi=DPI,
            metadata={"Title": title, "Description": description or title},
        )
        return buf.getvalue()
    raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")


def _plain_power(value: float, _pos: int | None = None) -> str:
    """A log axis's tick label in plain text: ``1e-9`` at powers of ten,
    nothing between them (as the mathtext formatter's default)."""
    import math

    if value <= 0 or not math.isfinite(value):
        return ""
    exponent = math.log10(value)
    if abs(exponent - round(exponent)) > 1e-9:
        return ""
    return f"1e{round(exponent)}"


def min_font_pt(fig: Figure) -> float:
    """The least font size [pt] whose text is :data:`MIN_TEXT_PX` high when
    ``fig`` is drawn :data:`PHONE_WIDTH_PX` wide (an SVG's user unit is the
    point, so the figure's width in points maps onto that width)."""
    width_pt = float(fig.get_figwidth()) * 72.0
    return MIN_TEXT_PX * width_pt / PHONE_WIDTH_PX


def readable(fig: Figure) -> None:
    """Raise every text of ``fig`` (titles, labels, legends, annotations, tick
    labels) to at least :func:`min_font_pt`."""
    from matplotlib.text import Text

    least = min_font_pt(fig)
    for text in fig.findobj(Text):
        if text.get_fontsize() < least:
            text.set_fontsize(least)
    from matplotlib.ticker import FuncFormatter, LogFormatterMathtext

    axes = [*fig.axes, *(c for ax in fig.axes for c in ax.child_axes)]
    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            for fmt, setter in (
                (axis.get_major_formatter(), axis.set_major_formatter),
                (axis.get_minor_formatter(), axis.set_minor_formatter),
            ):
                # powers of ten in plain text ("1e-9"): mathtext draws the
                # exponent at 70 % of the label's size
                if isinstance(fmt, LogFormatterMathtext):
                    setter(FuncFormatter(_plain_power))
            for ticks in (axis.get_major_ticks(), axis.get_minor_ticks()):
                if ticks and ticks[0].label1.get_fontsize() < least:
                    axis.set_tick_params(which="both", labelsize=least)


def message_figure(title: str, message: str) -> Figure:
    """A figure that says there is nothing to plot, and why."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    ax = fig.subplots()
    ax.set_axis_off()
    fig.suptitle(plain(title), fontsize=13)
    ax.text(
        0.5,
        0.5,
        plain(message),
        ha="center",
        va="center",
        wrap=True,
        fontsize=12,
        transform=ax.transAxes,
        bbox={"boxstyle": "round,pad=0.8", "facecolor": "0.95", "edgecolor": "0.5"},
    )
    return fig


def iter_lines(text: str, width: int = 90) -> Iterator[str]:
    """Split ``text`` at spaces into lines of at most ``width`` characters."""
    line = ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            yield line
            line = word
        else:
            line = f"{line} {word}" if line else word
    if line:
        yield line
