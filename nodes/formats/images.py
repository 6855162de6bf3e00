"""Picture files: PNG stills, GIF and MP4 movies, each written atomically and naming its renderer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from animsynth.nodes.formats.atomic import atomic_write, staging_folder
from animsynth.nodes.kernels.errors import InvalidInput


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
    """Write frames as a looping animated GIF, atomically; see :func:`write_movie`."""
    from PIL import Image

    frames = [Image.fromarray(image) for image in images]
    comment = "; ".join(f"{k}: {v}" for k, v in metadata_text(renderer).items())
    with atomic_write(path) as file:
        frames[0].save(file, format="GIF", save_all=True, append_images=frames[1:],
                       duration=round(1000 / fps), loop=0, comment=comment)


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
