"""What a picture needs to be read: colour bars, legends and captions.

Drawn with PIL's ImageDraw and its default bitmap font, beside the mesh
rather than over it: a decorated picture renders its mesh into a narrower
panel and puts a strip on its right, so the picture keeps the size asked
for. Pictures smaller than :data:`DECORATED` (thumbnails, tests) have no
room for text and are left plain.
"""

from __future__ import annotations

import numpy as np

DECORATED = (240, 180)  # smallest width and height that get a colour bar or legend
TEXT = (70, 70, 70)
LINE = 14  # pixels per line of the default font
BAR_STRIP = 72  # width of a colour bar strip
LEGEND_STRIP = 150  # width of a legend strip


def decorated(width: int, height: int) -> bool:
    """Whether a picture of this size gets its colour bar, legend or labels."""
    return width >= DECORATED[0] and height >= DECORATED[1]


def caption(image: np.ndarray, text: str, where: tuple[int, int] | None = None) -> np.ndarray:
    """A copy of ``image`` with a small caption, by default in its top-left corner.

    Parameters
    ----------
    image : (h, w, 3) uint8 array
    text : str
    where : (x, y) pixel of the text's top-left corner, or None

    Returns
    -------
    (h, w, 3) uint8 array
    """
    from PIL import Image, ImageDraw

    picture = Image.fromarray(image)
    margin = max(4, image.shape[0] // 60)
    ImageDraw.Draw(picture).text(where or (margin, margin), text, fill=TEXT)
    return np.asarray(picture)


def number(value: float) -> str:
    """A value as a tick label: three significant digits."""
    return f"{value:.3g}"


def colour_bar(height: int, low: float, high: float, colours, width: int = BAR_STRIP,
               title: str = "") -> np.ndarray:
    """A vertical colour bar, ``high`` at the top, with its values at five ticks.

    Parameters
    ----------
    height : int, pixels
    low, high : float, the values of the bar's ends
    colours : callable taking (p,) values in [0, 1] to (p, 3) RGB in [0, 1]
        (e.g. :func:`animsynth.nodes.kernels.shading.blue_to_red`)
    width : int, pixels of the strip
    title : str, drawn above the bar

    Returns
    -------
    (height, width, 3) uint8 array on white
    """
    from PIL import Image, ImageDraw

    strip = np.full((height, width, 3), 255, np.uint8)
    top, bottom = LINE + 10, height - 10
    x0, x1 = 8, 22
    t = np.linspace(1.0, 0.0, bottom - top)  # top row is the high end
    strip[top:bottom, x0:x1] = np.round(np.asarray(colours(t)) * 255).astype(np.uint8)[:, None]
    picture = Image.fromarray(strip)
    draw = ImageDraw.Draw(picture)
    draw.rectangle((x0 - 1, top - 1, x1, bottom), outline=TEXT)
    for fraction in np.linspace(0.0, 1.0, 5):
        y = round(bottom - 1 - fraction * (bottom - top - 1))
        draw.line((x1, y, x1 + 3, y), fill=TEXT)
        draw.text((x1 + 6, y - 5), number(low + fraction * (high - low)), fill=TEXT)
    if title:
        draw.text((4, 4), title, fill=TEXT)
    return np.asarray(picture)


def legend(height: int, entries: list[tuple[np.ndarray, str]], width: int = LEGEND_STRIP,
           ) -> np.ndarray:
    """A list of colour swatches and their names, as many as fit the height.

    Parameters
    ----------
    height : int, pixels
    entries : (rgb (3,) float in [0, 1], text) pairs, most important first
    width : int, pixels of the strip

    Returns
    -------
    (height, width, 3) uint8 array on white; entries that do not fit are
    summed up in a last line "+ N more".
    """
    from PIL import Image, ImageDraw

    picture = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(picture)
    fits = max((height - 16) // LINE, 1)
    shown = entries if len(entries) <= fits else entries[:fits - 1]
    for row, (rgb, text) in enumerate(shown):
        y = 8 + row * LINE
        fill = tuple(int(c) for c in np.round(np.clip(rgb, 0, 1) * 255))
        draw.rectangle((6, y + 1, 16, y + 10), fill=fill, outline=TEXT)
        draw.text((22, y), text, fill=TEXT)
    if len(shown) < len(entries):
        draw.text((22, 8 + len(shown) * LINE), f"+ {len(entries) - len(shown)} more", fill=TEXT)
    return np.asarray(picture)
