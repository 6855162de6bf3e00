"""Picture files: PNG stills, GIF and MP4 movies, each written atomically and naming its renderer."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from animsynth.nodes.formats.atomic import atomic_write, staging_folder
from animsynth.nodes.kernels.errors import InvalidInput

GIF_COLOURS = 256  # GIF's limit
PALETTE_SAMPLE = 1 << 15  # pixels a movie's palette is chosen from, from all its frames


def metadata_text(renderer: str) -> dict[str, str]:
    """What a picture file says about itself."""
    return {"Software": "animsynth", "Renderer": renderer}


def write_png(path: str | os.PathLike, image: np.ndarray, renderer: str) -> None:
    """Write an RGB image as PNG, atomically, naming the renderer in its text chunks.

    Parameters
    ----------
    path : destination file
    image : (h, w, 3) uint8 array
    renderer : str, stored as the PNG text "Renderer"
    """
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    info = PngInfo()
    for key, value in metadata_text(renderer).items():
        info.add_text(key, value)
    with atomic_write(path) as file:
        Image.fromarray(image).save(file, format="PNG", pnginfo=info)


def write_movie(path: str | os.PathLike, images: list[np.ndarray], fps: float, renderer: str,
                ) -> None:
    """Write frames as an animated GIF (looping) or, for a ``.mp4`` path, an H.264 video.

    GIF stores frame times in hundredths of a second, so the played rate is
    the nearest one it can express. Identical consecutive frames are merged
    into one longer frame by the GIF encoder. MP4 needs ``imageio-ffmpeg``.

    Parameters
    ----------
    path : destination file, ``.gif`` or ``.mp4``
    images : list of (h, w, 3) uint8 arrays
    fps : float, frames per second
    renderer : str, stored in the GIF comment
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        write_gif(path, images, fps, renderer)
    elif suffix == ".mp4":
        write_mp4(path, images, fps)
    else:
        raise InvalidInput(f"{path}: cannot write {suffix or 'files without extension'}; "
                           "use .gif or .mp4")


def write_gif(path: str | os.PathLike, images: list[np.ndarray], fps: float, renderer: str,
              ) -> None:
    """Write frames as a looping animated GIF, atomically; see :func:`write_movie`.

    One palette serves the whole movie (:func:`movie_palette`), and every
    pixel takes its nearest colour in it (:func:`palette_indices`): Pillow's
    own conversion quantizes every frame anew, about 15 ms a frame at
    480x360, where this takes about 3.
    """
    from PIL import Image

    palette = movie_palette(images)
    frames = []
    for indices in palette_indices(images, palette):
        frame = Image.fromarray(indices, mode="P")
        frame.putpalette(palette.tobytes())
        frames.append(frame)
    comment = "; ".join(f"{k}: {v}" for k, v in metadata_text(renderer).items())
    with atomic_write(path) as file:
        # optimize=False: Pillow's optimization would re-index every frame to a palette of its own.
        frames[0].save(file, format="GIF", save_all=True, append_images=frames[1:],
                       duration=round(1000 / fps), loop=0, comment=comment, optimize=False)


def movie_palette(images: list[np.ndarray], colours: int = GIF_COLOURS,
                  sample: int = PALETTE_SAMPLE) -> np.ndarray:
    """One palette for all frames: Pillow's median cut of pixels sampled from every frame.

    The same pixels are sampled every time (a fixed seed), so the same frames
    make the same file.

    Parameters
    ----------
    images : list of (h, w, 3) uint8 arrays
    colours : int, at most 256 (GIF's limit)
    sample : int, pixels sampled in all, as many from each frame

    Returns
    -------
    (c, 3) uint8 array, c <= colours (fewer when the frames have fewer colours)
    """
    from PIL import Image

    rng = np.random.default_rng(0)
    each = max(1, sample // len(images))
    pixels = np.concatenate([image.reshape(-1, 3)[rng.integers(0, image.shape[0] * image.shape[1], each)]
                             for image in images])
    quantized = Image.fromarray(pixels[None]).quantize(colours, method=Image.Quantize.MEDIANCUT)
    palette = np.array(quantized.getpalette(), dtype=np.uint8).reshape(-1, 3)
    return palette[:len(quantized.getcolors(colours))]


def palette_indices(images: list[np.ndarray], palette: np.ndarray) -> list[np.ndarray]:
    """Every pixel's nearest palette colour (RGB distance), looked up exactly.

    The nearest entry is searched once per distinct colour of all frames (a
    k-d tree of the palette), and every pixel is then mapped by a table
    indexed by its 24-bit colour: a movie has a few thousand distinct
    colours among millions of pixels.

    Parameters
    ----------
    images : list of (h, w, 3) uint8 arrays, all of one size
    palette : (c, 3) uint8 array, c <= 256

    Returns
    -------
    list of (h, w) uint8 arrays of indices into ``palette``
    """
    from scipy.spatial import cKDTree

    shape = images[0].shape
    if any(image.shape != shape for image in images):
        raise InvalidInput(f"movie frames differ in size: {sorted({i.shape for i in images})}")
    present = np.zeros(1 << 24, dtype=bool)
    for code in rgb_codes(images):
        present[code] = True
    seen = np.flatnonzero(present)
    colours = np.stack([seen & 255, (seen >> 8) & 255, seen >> 16], axis=1)
    table = np.zeros(1 << 24, dtype=np.uint8)
    table[seen] = cKDTree(palette.astype(np.float64)).query(colours)[1]
    return [np.take(table, code).reshape(shape[:2]) for code in rgb_codes(images)]


def rgb_codes(images: list[np.ndarray]) -> Iterator[np.ndarray]:
    """Every pixel's colour as one number, red + 256 green + 65536 blue, image by image.

    Pixel i's three bytes and the next one's first are read as one
    little-endian 32-bit word at byte 3 i, and masked to 24 bits: one pass
    over each image, into one buffer (numpy is slow on rows of three, and
    fresh arrays cost page faults).

    Parameters
    ----------
    images : list of (h, w, 3) uint8 arrays, all of one size

    Yields
    ------
    (h * w,) uint32 array per image; one buffer, overwritten by the next image
    """
    h, w, _ = images[0].shape
    padded = np.zeros(3 * h * w + 1, dtype=np.uint8)  # the last pixel's word ends a byte past it
    words = np.ndarray((h * w,), dtype="<u4", buffer=padded, strides=(3,))
    code = np.empty(h * w, dtype=np.uint32)
    for image in images:
        padded[:-1] = image.reshape(-1)
        np.bitwise_and(words, 0xFFFFFF, out=code)
        yield code


def write_mp4(path: str | os.PathLike, images: list[np.ndarray], fps: float) -> None:
    """Write frames as an H.264 MP4 with imageio-ffmpeg, atomically; see :func:`write_movie`."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise InvalidInput(f"{path}: writing MP4 needs the package imageio-ffmpeg "
                           "(pip install imageio-ffmpeg); .gif works without it") from None
    path = Path(path)
    h, w, _ = images[0].shape
    # yuv420p, which every player reads, needs even sizes: pad with white.
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    with staging_folder(path.parent) as staging:
        temporary = staging / path.name
        writer = imageio_ffmpeg.write_frames(str(temporary), (w + w % 2, h + h % 2), fps=fps,
                                             macro_block_size=1, quality=8)
        writer.send(None)
        try:
            for image in images:
                writer.send(np.ascontiguousarray(np.pad(image, pad, constant_values=255)))
        finally:
            writer.close()
        os.replace(temporary, path)
