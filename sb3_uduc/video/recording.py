"""Playing a saved model deterministically on one or more envs and rendering its episodes."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.video.frames import (
    VideoError,
    check_writable,
    default_label,
    resize_frame,
    tile_frames,
    write_video,
)

__all__ = ["record_episodes", "record_video"]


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
    """Play deterministic episodes of a policy on one env and render them.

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
            frames = [resize_frame(np.asarray(env.render()), size)]
            total, t, done = 0.0, 0, False
            while not done and (steps is None or t < steps):
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                t += 1
                done = bool(terminated or truncated)
                if t % every == 0 or done or t == steps:
                    frames.append(resize_frame(np.asarray(env.render()), size))
                if on_frame is not None:
                    on_frame()
            all_frames.append(frames)
            returns.append(total)
    finally:
        env.close()
    return all_frames, returns, fps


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
    (:func:`tile_frames`), labelled with their perturbations (:func:`default_label`), and an episode that ends
    early holds its last frame until the longest one ends.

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

    if not Path(model_path).is_file():
        raise VideoError(f"--model {model_path}: no such file")
    out = Path(out)
    check_writable(out)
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
