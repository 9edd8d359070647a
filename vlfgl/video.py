"""Animations out: an MP4 (H.264, through imageio-ffmpeg's own ffmpeg) and a GIF whose 256
colours are chosen for the animation and dithered, so that smooth shading does not break into
bands."""
from __future__ import annotations

from pathlib import Path

import numpy as np

GIF_COLOURS = 256
PALETTE_FRAMES = 8          # frames sampled evenly to choose the GIF's one palette from


def _frames(frames) -> np.ndarray:
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8 or len(arr) == 0:
        raise ValueError(f"frames: expected (n > 0, H, W, 3) uint8 images, got {arr.shape} {arr.dtype}")
    return arr


def _bar(n, what, progress):
    from tqdm import tqdm

    return tqdm(total=n, desc=what, unit="frame", leave=False, disable=not progress)


def write_gif(path, frames, fps: float, progress: bool = False) -> Path:
    """A looping GIF of ``frames`` ((n, H, W, 3) uint8) at ``fps``: one adaptive palette for the
    whole animation (median cut over a few frames, so that it does not flicker from frame to
    frame) and Floyd-Steinberg dithering against it. ``progress``: a bar over the frames."""
    from PIL import Image

    arr = _frames(frames)
    pick = np.unique(np.linspace(0, len(arr) - 1, min(PALETTE_FRAMES, len(arr))).astype(int))
    mosaic = Image.fromarray(np.concatenate(arr[pick], axis=0))
    palette = mosaic.quantize(colors=GIF_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    images = []
    with _bar(len(arr), "GIF", progress) as bar:
        for f in arr:
            images.append(Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG))
            bar.update(1)
    path = Path(path)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)),
                   loop=0, optimize=False, disposal=1)
    return path


def write_mp4(path, frames, fps: float, progress: bool = False) -> Path:
    """An H.264 MP4 (yuv420p: plays everywhere) of ``frames`` at ``fps``, through the ffmpeg
    that imageio-ffmpeg ships. Odd sizes are padded to even ones by one black row or column
    (yuv420p halves the chroma). ``progress``: a bar over the frames."""
    import imageio_ffmpeg

    arr = _frames(frames)
    n, h, w, _ = arr.shape
    H, W = h + (h % 2), w + (w % 2)
    if (H, W) != (h, w):
        padded = np.zeros((n, H, W, 3), np.uint8)
        padded[:, :h, :w] = arr
        arr = padded
    path = Path(path)
    writer = imageio_ffmpeg.write_frames(str(path), (W, H), fps=float(fps), codec="libx264",
                                         pix_fmt_out="yuv420p", quality=8, macro_block_size=1)
    writer.send(None)
    try:
        with _bar(len(arr), "MP4", progress) as bar:
            for f in arr:
                writer.send(np.ascontiguousarray(f))
                bar.update(1)
    finally:
        writer.close()
    return path
