"""``python -m sb3_uduc video``: the command line of :func:`sb3_uduc.video.record_video`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_uduc.video.frames import EXTRA_HINT, VideoError, parse_size
from sb3_uduc.video.recording import record_video

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sb3_uduc video`` argument parser.

    :return: the parser
    """
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc video",
        description=(
            "Record deterministic episodes of a saved model to an MP4 or GIF, headless (EGL, else OSMesa). "
            "Several --env IDs play the same policy on each and tile the frames side by side, labelled. "
            f"GIFs need only Pillow; MP4 needs the [video] extra: {EXTRA_HINT}."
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
