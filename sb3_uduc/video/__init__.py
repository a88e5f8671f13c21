"""Pictures of a policy: ``python -m sb3_uduc video`` records deterministic episodes of a saved model to MP4 / GIF.

Examples::

    python -m sb3_uduc video --model logs/sac/UDUC_WalkerStand-v0_0/model.zip --env UDUC/WalkerStand-thigh0.6-v0
    python -m sb3_uduc video --model run.zip --env UDUC/WalkerStand-v0 UDUC/WalkerStand-thigh0.4-v0 \\
        UDUC/WalkerStand-thigh0.6-v0 --out side_by_side.gif --steps 200 --size 160x120

Several ``--env`` IDs play the same policy on each (same seeds) and tile the frames horizontally, each tile
labelled with its perturbation. Any zip of the project's learners loads (SACWithModel, TD3WithModel, TQCWithModel,
CrossQWithModel, FastSAC, plain SB3 / sb3-contrib models: :func:`sb3_uduc.evaluation.saved_models.load_model`).

Rendering is headless (dm_control through EGL, else OSMesa: :func:`sb3_uduc.envs.select_render_backend`); where
no OpenGL backend works the command stops with one line (:class:`~sb3_uduc.envs.dmc.RenderError`). The cart-pole
is a numpy drawing and renders everywhere. GIFs are written by Pillow; MP4 needs the ``[video]`` extra (imageio,
imageio-ffmpeg).

Modules: :mod:`~sb3_uduc.video.frames` (tiles, labels, writing files), :mod:`~sb3_uduc.video.recording` (playing a
model and rendering), :mod:`~sb3_uduc.video.cli` (the command).
"""

from __future__ import annotations

from sb3_uduc.video.cli import build_parser, main
from sb3_uduc.video.frames import (
    VIDEO_SUFFIXES,
    VideoError,
    default_label,
    parse_size,
    tile_frames,
    write_video,
)
from sb3_uduc.video.recording import record_episodes, record_video

__all__ = [
    "VIDEO_SUFFIXES",
    "VideoError",
    "build_parser",
    "default_label",
    "main",
    "parse_size",
    "record_episodes",
    "record_video",
    "tile_frames",
    "write_video",
]
