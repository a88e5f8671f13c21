"""Frames to files: tiles with labels, sizes, GIF (Pillow) and MP4 (imageio-ffmpeg) writing."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "EXTRA_HINT",
    "VIDEO_SUFFIXES",
    "VideoError",
    "default_label",
    "parse_size",
    "resize_frame",
    "tile_frames",
    "write_video",
]

#: Output formats, by file suffix.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")
#: The install hint of the optional dependencies.
EXTRA_HINT = 'pip install -e ".[video]" (imageio, imageio-ffmpeg)'


class VideoError(ValueError):
    """Bad input to the video command (file type, size, missing optional dependency, rendering unavailable)."""


def parse_size(text: str) -> tuple[int, int]:
    """Parse a ``WxH`` size.

    :param text: e.g. ``"320x240"``
    :return: ``(width, height)``
    :raises VideoError: unless both are positive integers
    """
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit() or int(width) < 16 or int(height) < 16:
        raise VideoError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, each at least 16, e.g. 320x240")
    return int(width), int(height)


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` written in its top-left corner on a dark band (Pillow's default font)."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    _, _, right, bottom = draw.textbbox((3, 2), text)
    draw.rectangle((0, 0, min(right + 3, image.width), bottom + 3), fill=(0, 0, 0))
    draw.text((3, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def tile_frames(frames: Sequence[np.ndarray], labels: Sequence[str] | None = None) -> np.ndarray:
    """Tile RGB frames horizontally, each with an optional label in its top-left corner.

    Frames of different heights are padded at the bottom with black to the tallest.

    :param frames: ``uint8`` arrays of shape ``(height, width, 3)``
    :param labels: one text per frame (``None``: no labels)
    :return: a ``uint8`` array ``(max height, sum of widths, 3)``
    :raises ValueError: for no frames, a frame that is not ``(H, W, 3)``, or a label count that differs
    """
    if not frames:
        raise ValueError("tile_frames: no frames")
    if labels is not None and len(labels) != len(frames):
        raise ValueError(f"tile_frames: {len(labels)} labels for {len(frames)} frames")
    height = max(f.shape[0] for f in frames)
    tiles = []
    for i, frame in enumerate(frames):
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"tile_frames: frame {i} has shape {frame.shape}, expected (height, width, 3)")
        tile = np.zeros((height, frame.shape[1], 3), dtype=np.uint8)
        tile[: frame.shape[0]] = frame
        tiles.append(_label(tile, labels[i]) if labels is not None else tile)
    return np.concatenate(tiles, axis=1)


def default_label(env_id: str) -> str:
    """A short tile label: ``"nominal"`` for a suite task's base ID, its parameters for a perturbed one.

    :param env_id: e.g. ``"UDUC/WalkerStand-thigh0.6-v0"``
    :return: e.g. ``"thigh 0.6"`` (``"nominal"``, or the ID itself for a non-suite ID)
    """
    from sb3_uduc.envs import format_value, is_uduc_id, parse_env_id

    if not is_uduc_id(env_id):
        return env_id
    spec, params = parse_env_id(env_id)
    if not params:
        return "nominal"
    return ", ".join(f"{spec.params[name].short} {format_value(value)}" for name, value in params.items())


def resize_frame(frame: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """Resize an RGB frame (bilinear, Pillow) unless it already has the size.

    :param frame: ``uint8`` array ``(height, width, 3)``
    :param size: ``(width, height)``, or ``None`` for no change
    :return: the frame at ``size``
    """
    if size is None or (frame.shape[1], frame.shape[0]) == size:
        return frame
    from PIL import Image

    return np.asarray(Image.fromarray(frame).resize(size, Image.Resampling.BILINEAR))


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad a frame to even height and width (H.264 with yuv420p needs them)."""
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    if not (pad_h or pad_w):
        return frame
    return np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)))


def _write_gif(frames: Sequence[np.ndarray], path: Path, fps: float, colors: int) -> None:
    """An animated GIF through Pillow: one palette for all frames (from a sample of them), no dithering.

    A shared palette and no dithering keep the LZW compression effective (dithering noise does not compress).
    Pillow merges identical consecutive frames into one longer frame (the timing stays the same).
    """
    from PIL import Image

    sample = frames[:: max(1, len(frames) // 8)][:8]
    mosaic = Image.fromarray(np.concatenate(sample, axis=0))
    palette = mosaic.quantize(colors=colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0, optimize=False
    )


def check_writable(path: str | Path) -> None:
    """Check, before any rendering, that :func:`write_video` can write this file type here.

    :param path: the output file
    :raises VideoError: for a suffix other than ``.mp4`` / ``.gif``, or ``.mp4`` without imageio / imageio-ffmpeg
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise VideoError(
            f"--out {path}: unknown video type {path.suffix!r}; valid choices: {', '.join(VIDEO_SUFFIXES)}"
        )
    if suffix == ".mp4":
        try:
            import imageio.v3  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError as exc:
            raise VideoError(
                f"--out {path}: writing .mp4 needs imageio and imageio-ffmpeg: {EXTRA_HINT}; or write a .gif"
            ) from exc


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float, *, colors: int = 128) -> Path:
    """Write RGB frames to an MP4 (H.264 through imageio-ffmpeg) or a looping animated GIF, by ``path``'s suffix.

    GIFs are written by Pillow (a dependency of matplotlib, so always installed); MP4 needs the ``[video]``
    extra (imageio, imageio-ffmpeg).

    :param frames: ``uint8`` arrays ``(height, width, 3)`` of one size
    :param path: ``*.mp4`` or ``*.gif``; its folder is created
    :param fps: frames per second (a GIF stores whole milliseconds per frame)
    :param colors: GIF palette size, 2-256 (fewer: smaller files)
    :return: the path written
    :raises VideoError: for another suffix, no frames, a bad palette size, or for MP4 without imageio-ffmpeg
    """
    path = Path(path)
    check_writable(path)
    if not frames:
        raise VideoError("no frames to write")
    if not 2 <= colors <= 256:
        raise VideoError(f"--colors {colors}: a GIF palette has 2 to 256 colors")
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    stack = [_even(np.asarray(f, dtype=np.uint8)) for f in frames]
    if suffix == ".gif":
        _write_gif(stack, path, fps, colors)
    else:
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(stack), extension=".mp4", plugin="FFMPEG", fps=fps, macro_block_size=2)
    return path
