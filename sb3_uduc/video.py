"""Pictures of a policy: ``python -m sb3_uduc video`` records deterministic episodes of a saved model to MP4 / GIF.

Examples::

    python -m sb3_uduc video --model logs/sac/UDUC_WalkerStand-v0_0/model.zip --env UDUC/WalkerStand-thigh0.6-v0
    python -m sb3_uduc video --model run.zip --env UDUC/WalkerStand-v0 UDUC/WalkerStand-thigh0.4-v0 \\
        UDUC/WalkerStand-thigh0.6-v0 --out side_by_side.gif --steps 200 --size 160x120

Several ``--env`` IDs play the same policy on each (same seeds) and tile the frames horizontally, each tile
labelled with its ID. Any zip of the project's learners loads (SACWithModel, TD3WithModel, TQCWithModel,
CrossQWithModel, FastSAC, plain SB3 / sb3-contrib models: :func:`sb3_uduc.evaluation.saved_models.load_model`).

Rendering is headless (dm_control through EGL, else OSMesa: :func:`sb3_uduc.envs.select_render_backend`); where
no OpenGL backend works the command stops with one line (:class:`~sb3_uduc.envs.dmc.RenderError`). The cart-pole
is a numpy drawing and renders everywhere. GIFs are written by Pillow; MP4 needs the ``[video]`` extra (imageio,
imageio-ffmpeg).
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "VIDEO_SUFFIXES",
    "VideoError",
    "default_label",
    "parse_size",
    "record_episodes",
    "record_video",
    "tile_frames",
    "write_video",
]

#: Output formats, by file suffix.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")
#: The install hint of the optional dependencies.
_EXTRA_HINT = 'pip install -e ".[video]" (imageio, imageio-ffmpeg)'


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


def _resize(frame: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or (frame.shape[1], frame.shape[0]) == size:
        return frame
    from PIL import Image

    return np.asarray(Image.fromarray(frame).resize(size, Image.Resampling.BILINEAR))


def _make_render_env(env_id: str, size: tuple[int, int] | None) -> Any:
    from sb3_uduc.envs import is_uduc_id, make_env, parse_env_id

    if size is not None and is_uduc_id(env_id) and parse_env_id(env_id)[0].domain != "cartpole":
        # dm_control renders at the requested size directly (sharper than resizing its default 320x240)
        return make_env(env_id, render_mode="rgb_array", render_kwargs={"width": size[0], "height": size[1]})
    return make_env(env_id, render_mode="rgb_array")


def record_episodes(
    model: Any,
    env_id: str,
    *,
    episodes: int = 1,
    steps: int | None = None,
    seed: int = 0,
    size: tuple[int, int] | None = None,
    every: int = 1,
    on_frame: Callable[[], None] | None = None,
) -> tuple[list[list[np.ndarray]], list[float], float]:
    """Play deterministic episodes of a policy on one env and render every step.

    Episode ``i`` starts from ``env.reset(seed=seed + i)`` and acts with ``model.predict(obs,
    deterministic=True)``; its frames are the reset state and the state after every ``every``-th step (and after
    the last one).

    :param model: anything with SB3's ``predict`` (a loaded model)
    :param env_id: a suite ID or any gymnasium ID that supports ``render_mode="rgb_array"``
    :param episodes: how many episodes
    :param steps: at most this many env steps per episode (``None``: until the episode ends)
    :param seed: seed of the first episode's reset
    :param size: ``(width, height)`` of the frames (``None``: the env's own size)
    :param every: render every ``every``-th step only (smaller files; the returns count every step)
    :param on_frame: called after each env step (progress)
    :return: ``(frames of each episode, return of each episode, the env's frames per second / every)``
    :raises RenderError: when the env cannot render (no OpenGL backend)
    """
    env = _make_render_env(env_id, size)
    try:
        fps = float(env.metadata.get("render_fps") or 30) / every
        all_frames: list[list[np.ndarray]] = []
        returns: list[float] = []
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            frames = [_resize(np.asarray(env.render()), size)]
            total, t, done = 0.0, 0, False
            while not done and (steps is None or t < steps):
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                t += 1
                done = bool(terminated or truncated)
                if t % every == 0 or done or t == steps:
                    frames.append(_resize(np.asarray(env.render()), size))
                if on_frame is not None:
                    on_frame()
            all_frames.append(frames)
            returns.append(total)
    finally:
        env.close()
    return all_frames, returns, fps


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
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise VideoError(
            f"--out {path}: unknown video type {path.suffix!r}; valid choices: {', '.join(VIDEO_SUFFIXES)}"
        )
    if not frames:
        raise VideoError("no frames to write")
    if not 2 <= colors <= 256:
        raise VideoError(f"--colors {colors}: a GIF palette has 2 to 256 colors")
    if suffix == ".mp4":
        try:
            import imageio.v3 as iio
            import imageio_ffmpeg  # noqa: F401
        except ImportError as exc:
            raise VideoError(
                f"writing .mp4 needs imageio and imageio-ffmpeg: {_EXTRA_HINT}; or write a .gif"
            ) from exc
    path.parent.mkdir(parents=True, exist_ok=True)
    stack = [_even(np.asarray(f, dtype=np.uint8)) for f in frames]
    if suffix == ".gif":
        _write_gif(stack, path, fps, colors)
    else:
        iio.imwrite(path, np.stack(stack), extension=".mp4", plugin="FFMPEG", fps=fps, macro_block_size=2)
    return path


def record_video(
    model_path: str | Path,
    env_ids: Sequence[str],
    out: str | Path,
    *,
    episodes: int = 1,
    steps: int | None = None,
    seed: int = 0,
    fps: float | None = None,
    size: tuple[int, int] | None = None,
    every: int = 1,
    colors: int = 128,
    model_class: str = "auto",
    labels: Sequence[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Record deterministic episodes of a saved model on one or more envs to a video file.

    With several envs every one plays the same episodes (same reset seeds); the frames are tiled side by side
    (:func:`tile_frames`), labelled with their perturbations (:func:`default_label`), and an episode that ends early holds its last frame
    until the longest one ends.

    :param model_path: a saved model ``.zip`` of any of the project's learners or of SB3 / sb3-contrib
    :param env_ids: the envs to play on; their spaces must be those the model was trained on
    :param out: ``*.mp4`` or ``*.gif``
    :param episodes: episodes per env
    :param steps: at most this many env steps per episode (``None``: whole episodes)
    :param seed: reset seed of the first episode (episode ``i``: ``seed + i``)
    :param fps: frames per second of the video (``None``: the env's real time, its ``render_fps`` / ``every``)
    :param size: ``(width, height)`` of each tile (``None``: the env's own render size)
    :param every: keep every ``every``-th step's frame only (smaller files, same real-time speed by default)
    :param colors: GIF palette size (:func:`write_video`)
    :param model_class: ``"auto"`` (read from the zip) or ``"module:Class"``
    :param labels: the tiles' labels (``None``: :func:`default_label` of each env when there are several, none
        for one)
    :param progress: show a rich progress bar
    :return: ``{"path", "frames", "fps", "size" (width, height of the video), "returns" (env ID -> returns)}``
    :raises VideoError: for bad arguments or a missing optional dependency
    :raises RenderError: when an env cannot render (no OpenGL backend)
    :raises ModelEnvMismatchError: when the model was trained on other observation / action spaces
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sb3_uduc.evaluation.saved_models import check_model_env, load_model

    out = Path(out)
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise VideoError(
            f"--out {out}: unknown video type {out.suffix!r}; valid choices: {', '.join(VIDEO_SUFFIXES)}"
        )
    if not env_ids:
        raise VideoError("no env IDs given")
    if episodes < 1:
        raise VideoError(f"--episodes {episodes}: must be at least 1")
    if steps is not None and steps < 1:
        raise VideoError(f"--steps {steps}: must be at least 1")
    if not 2 <= colors <= 256:
        raise VideoError(f"--colors {colors}: a GIF palette has 2 to 256 colors")
    if every < 1:
        raise VideoError(f"--every {every}: must be at least 1")
    if fps is not None and fps <= 0:
        raise VideoError(f"--fps {fps}: must be positive")
    if not Path(model_path).is_file():
        raise VideoError(f"--model {model_path}: no such file")
    for env_id in env_ids:
        check_model_env(model_path, env_id)
    model = load_model(model_class, model_path)
    recorded: list[list[list[np.ndarray]]] = []
    returns: dict[str, list[float]] = {}
    env_fps: float | None = None
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not progress,
        transient=True,
    ) as bar:
        for env_id in env_ids:
            task = bar.add_task(f"playing {env_id}", total=None if steps is None else episodes * steps)
            frames, rets, rate = record_episodes(
                model,
                env_id,
                episodes=episodes,
                steps=steps,
                seed=seed,
                size=size,
                every=every,
                on_frame=functools.partial(bar.advance, task),
            )
            recorded.append(frames)
            returns[env_id] = rets
            env_fps = rate if env_fps is None else env_fps
    if labels is None and len(env_ids) > 1:
        labels = [default_label(env_id) for env_id in env_ids]
    video: list[np.ndarray] = []
    for episode in range(episodes):
        length = max(len(per_env[episode]) for per_env in recorded)
        for t in range(length):
            tiles = [per_env[episode][min(t, len(per_env[episode]) - 1)] for per_env in recorded]
            video.append(tile_frames(tiles, labels) if len(tiles) > 1 or labels else tiles[0])
    rate = float(fps if fps is not None else env_fps or 30)
    write_video(video, out, rate, colors=colors)
    return {
        "path": out,
        "frames": len(video),
        "fps": rate,
        "size": (int(video[0].shape[1]), int(video[0].shape[0])),
        "returns": returns,
    }


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sb3_uduc video`` argument parser.

    :return: the parser
    """
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc video",
        description=(
            "Record deterministic episodes of a saved model to an MP4 or GIF, headless (EGL, else OSMesa). "
            "Several --env IDs play the same policy on each and tile the frames side by side, labelled. "
            f"GIFs need only Pillow; MP4 needs the [video] extra: {_EXTRA_HINT}."
        ),
    )
    p.add_argument(
        "--model", required=True, help="a saved model .zip (SACWithModel, TD3WithModel, ..., SB3 SAC)"
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=None,
        metavar="ENV_ID",
        help="one or more env IDs, e.g. UDUC/WalkerStand-v0 UDUC/WalkerStand-thigh0.6-v0 (default: the env the "
        "model was trained on, read from the run files next to it)",
    )
    p.add_argument("--out", default="video.mp4", help="output file, .mp4 or .gif (default: video.mp4)")
    p.add_argument("--episodes", type=int, default=1, help="episodes per env (default: 1)")
    p.add_argument(
        "--steps", type=int, default=None, help="at most N env steps per episode (default: whole episodes)"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="reset seed of the first episode; episode i: seed + i (default: 0)",
    )
    p.add_argument("--fps", type=float, default=None, help="frames per second (default: the env's real time)")
    p.add_argument(
        "--size", default=None, metavar="WxH", help="size of each tile, e.g. 320x240 (default: the env's)"
    )
    p.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="N",
        help="keep every Nth step's frame (smaller GIFs; the default fps stays real time) (default: 1)",
    )
    p.add_argument(
        "--colors", type=int, default=128, help="GIF palette size, 2-256; fewer: smaller files (default: 128)"
    )
    p.add_argument(
        "--model-class", default="auto", help="'auto' (read from the zip, the default) or module:Class"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_uduc video``.

    :param argv: arguments without the program name
    :return: exit code (0 on success; 2 on bad input or when rendering / writing is not possible here, printed as
        one line)
    """
    args = build_parser().parse_args(None if argv is None else list(argv))
    from rich.console import Console

    from sb3_uduc.envs import EnvSpecError
    from sb3_uduc.envs.dmc import RenderError
    from sb3_uduc.evaluation.saved_models import saved_env_id

    console = Console()
    try:
        size = parse_size(args.size) if args.size is not None else None
        env_ids = args.env
        if env_ids is None:
            found = saved_env_id(args.model) if Path(args.model).is_file() else None
            if found is None:
                raise VideoError(
                    f"--env is needed: no run files next to {args.model} name the env it was trained on "
                    "(config.yml / results.json of `train`, <name>/args.yml of rl_zoo3, ../sweep.json of a sweep)"
                )
            env_ids = [found[0]]
            console.print(f"--env {env_ids[0]} (from {found[1]})")
        result = record_video(
            args.model,
            env_ids,
            args.out,
            episodes=args.episodes,
            steps=args.steps,
            seed=args.seed,
            fps=args.fps,
            size=size,
            every=args.every,
            colors=args.colors,
            model_class=args.model_class,
            progress=not args.no_progress,
        )
    except (VideoError, EnvSpecError, RenderError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    width, height = result["size"]
    rets = ", ".join(f"{k}: {' '.join(f'{r:.1f}' for r in v)}" for k, v in result["returns"].items())
    console.print(
        f"wrote {result['path']} ({result['frames']} frames, {width}x{height}, {result['fps']:g} fps); returns: {rets}"
    )
    return 0
