"""Videos of greedy evaluation episodes: frames from ``env.render()`` (``render_mode="rgb_array"``)
written as an animated GIF with Pillow, which every browser and MLflow's artifact viewer show.
One palette of up to 256 colours, taken from frames spread over the episode, serves every frame
(much faster than a palette per frame, and these renders have few colours). GIF merges identical
consecutive frames into one longer frame, so a file's frame count is its playing time over one
frame's delay (``gif_frames``).

Interface: ``as_frame(image, max_width)`` -> one uint8 RGB frame as it is kept while recording;
``write_gif(frames, path, fps, max_width)``. A frame wider than ``max_width`` is scaled down by the
smallest whole factor that fits as soon as it is rendered (a video's frames wait in memory until the
evaluation ends: CartPole's 600x400 renders are kept at 300x200, a quarter of the bytes); a tiny one
(MinAtar's 10x10 grid) is scaled up by a whole factor with nearest-neighbour sampling when the GIF is
written, so its cells stay sharp squares.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

MIN_WIDTH = 160  # pixels: smaller frames are enlarged to at least this
PALETTE_SAMPLES = 16  # frames the shared palette is drawn from


def as_frame(image: np.ndarray, max_width: int | None = None) -> np.ndarray:
    """An ``env.render()`` image as uint8 RGB ``[H, W, 3]`` (MinAtar renders floats in [0, 1]), scaled
    down to at most ``max_width`` pixels wide (None: as rendered)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"a rendered frame must be [H, W, 3] or [H, W, 4], got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.clip(np.rint(image * 255.0 if image.max(initial=0) <= 1.0 else image), 0, 255)
    frame = np.ascontiguousarray(image[..., :3], dtype=np.uint8)
    if max_width is not None and frame.shape[1] > max_width:
        # by a whole factor: a box filter over factor x factor pixels, fast and clean
        frame = np.asarray(Image.fromarray(frame).reduce(-(-frame.shape[1] // max_width)))
    return frame


def _enlarged(image: Image.Image, max_width: int) -> Image.Image:
    """A frame narrower than ``MIN_WIDTH`` (and ``max_width``) scaled up by a whole factor."""
    w, h = image.size
    if w > max_width:  # a frame recorded without its scaling
        return image.reduce(-(-w // max_width))
    if w < min(MIN_WIDTH, max_width):
        factor = max(1, min(-(-MIN_WIDTH // w), max_width // w))  # ceil, within max_width
        return image.resize((w * factor, h * factor), Image.Resampling.NEAREST)
    return image


def write_gif(frames: Sequence[np.ndarray], path: Path, fps: float, max_width: int) -> Path:
    """Write ``frames`` (uint8 RGB) to ``path`` as a looping GIF at ``fps`` (GIF delays are whole
    milliseconds, at least 20). Written to a temporary name first, so a crash leaves no half file."""
    if not frames:
        raise ValueError("no frames to write")
    images = [_enlarged(Image.fromarray(f), max_width) for f in frames]
    picks = np.linspace(0, len(images) - 1, min(PALETTE_SAMPLES, len(images))).round().astype(int)
    w, h = images[0].size
    mosaic = Image.new("RGB", (w, h * len(picks)))
    for i, pick in enumerate(picks):
        mosaic.paste(images[pick], (0, h * i))
    palette = mosaic.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    indexed = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    tmp = path.with_name(path.name + ".tmp")
    indexed[0].save(
        tmp,
        format="GIF",
        save_all=True,
        append_images=indexed[1:],
        duration=gif_delay_ms(fps),
        loop=0,
    )
    tmp.replace(path)
    return path


def gif_delay_ms(fps: float) -> int:
    """A frame's delay: GIF counts hundredths of a second, and browsers slow anything under 20 ms."""
    return max(20, 10 * round(100 / fps))


def gif_frames(path: Path, fps: float) -> int:
    """How many frames a GIF that ``write_gif`` wrote at ``fps`` holds: its playing time over one
    frame's delay (identical consecutive frames, merged in the file, counted as they were)."""
    with Image.open(path) as gif:
        total = 0
        for i in range(gif.n_frames):  # type: ignore[attr-defined]
            gif.seek(i)
            total += gif.info["duration"]
    return round(total / gif_delay_ms(fps))
