"""``python -m sb3_uduc video``: tiling, recording a saved model, the file it writes and its errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sb3_uduc.video import VideoError, main, parse_size, record_video, tile_frames, write_video

CARTPOLE = "UDUC/CartpoleBalance-v0"
needs_ffmpeg = pytest.mark.skipif(
    importlib.util.find_spec("imageio") is None or importlib.util.find_spec("imageio_ffmpeg") is None,
    reason="imageio-ffmpeg is not installed (the [video] extra)",
)


def _frame(value: int, height: int = 8, width: int = 6) -> np.ndarray:
    return np.full((height, width, 3), value, dtype=np.uint8)


def test_tile_frames_concatenates_horizontally_and_pads_to_the_tallest():
    tiled = tile_frames([_frame(10, 8, 6), _frame(200, 5, 4)])
    assert tiled.shape == (8, 10, 3) and tiled.dtype == np.uint8
    assert (tiled[:, :6] == 10).all()
    assert (tiled[:5, 6:] == 200).all() and (tiled[5:, 6:] == 0).all()


def test_tile_frames_writes_each_label_into_its_own_tile():
    frames = [_frame(128, 40, 80), _frame(128, 40, 80)]
    plain = tile_frames(frames)
    labelled = tile_frames(frames, ["nominal", "thigh0.6"])
    changed = np.any(labelled != plain, axis=2)
    assert changed[:, :80].any() and changed[:, 80:].any()  # a label in both tiles
    assert not changed[25:].any()  # only a small band at the top


@pytest.mark.parametrize(
    ("frames", "labels", "match"),
    [
        ([], None, "no frames"),
        ([_frame(1)], ["a", "b"], "2 labels for 1 frames"),
        ([np.zeros((4, 4))], None, "shape"),
    ],
)
def test_tile_frames_rejects_bad_input(frames, labels, match):
    with pytest.raises(ValueError, match=match):
        tile_frames(frames, labels)


def test_parse_size():
    assert parse_size("320x240") == (320, 240)
    for bad in ("320", "axb", "8x8", "320x-1"):
        with pytest.raises(VideoError, match="WIDTHxHEIGHT"):
            parse_size(bad)


def test_write_video_names_the_valid_types(tmp_path):
    with pytest.raises(VideoError, match=r"valid choices: \.mp4, \.gif"):
        write_video([_frame(0)], tmp_path / "x.avi", 10)


@pytest.fixture(scope="module")
def cartpole_zip(tmp_path_factory) -> Path:
    """A freshly constructed (untrained) SACWithModel on the cart-pole, saved."""
    from sb3_uduc import SACWithModel

    model = SACWithModel(
        CARTPOLE, zoo_variant="cpu", seed=0, policy_kwargs={"net_arch": [16, 16]}, model_hidden=[16, 16]
    )
    path = tmp_path_factory.mktemp("video_model") / "untrained.zip"
    model.save(path)
    return path


def _gif_frames(path: Path) -> np.ndarray:
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        return np.stack([np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(image)])


def test_record_gif_of_an_untrained_model_has_the_frames_and_size(cartpole_zip, tmp_path):
    out = tmp_path / "cartpole.gif"
    result = record_video(cartpole_zip, [CARTPOLE], out, steps=4, size=(120, 80), progress=False)
    assert out.is_file() and result["path"] == out
    assert result["frames"] == 5  # the reset state + 4 steps
    assert result["size"] == (120, 80) and result["fps"] == 50  # the cart-pole's render_fps
    frames = _gif_frames(out)
    assert frames.shape[0] == 5 and frames.shape[1:3] == (80, 120)


def test_side_by_side_tiles_one_tile_per_env(cartpole_zip, tmp_path):
    out = tmp_path / "tiles.gif"
    envs = [CARTPOLE, "UDUC/CartpoleBalance-length2-v0", "UDUC/CartpoleBalance-mass2-v0"]
    result = record_video(cartpole_zip, envs, out, steps=4, size=(100, 60), fps=10, progress=False)
    assert result["size"] == (300, 60) and result["frames"] == 5 and set(result["returns"]) == set(envs)
    assert _gif_frames(out).shape[1:3] == (60, 300)


def test_every_keeps_every_nth_frame_and_the_last_one(cartpole_zip, tmp_path):
    result = record_video(
        cartpole_zip, [CARTPOLE], tmp_path / "e.gif", steps=5, every=2, size=(64, 48), progress=False
    )
    assert result["frames"] == 4 and result["fps"] == 25  # steps 0, 2, 4, 5; real time: 50 fps / 2
    assert _gif_frames(tmp_path / "e.gif").shape[0] == 4


def test_write_gif_frames_and_colors(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (30, 40, 3), dtype=np.uint8) for _ in range(3)]
    write_video(frames, tmp_path / "r.gif", 10, colors=16)
    read = _gif_frames(tmp_path / "r.gif")
    assert read.shape == (3, 30, 40, 3) and len(np.unique(read.reshape(-1, 3), axis=0)) <= 16
    with pytest.raises(VideoError, match="2 to 256 colors"):
        write_video(frames, tmp_path / "r.gif", 10, colors=1)


@needs_ffmpeg
def test_record_mp4_via_the_command(cartpole_zip, tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "cartpole.mp4"
    code = main(
        ["--model", str(cartpole_zip), "--env", CARTPOLE, "--out", str(out), "--steps", "4", "--size", "64x48",
         "--episodes", "2", "--no-progress"]
    )  # fmt: skip
    assert code == 0 and "wrote" in capsys.readouterr().out
    frames = iio.imread(out, index=None, plugin="FFMPEG")
    assert frames.shape[0] == 10 and frames.shape[1:3] == (48, 64)


def test_command_errors_are_one_line_with_the_choices(cartpole_zip, tmp_path, capsys):
    assert main(["--model", str(cartpole_zip), "--env", CARTPOLE, "--out", str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "valid choices: .mp4, .gif" in err
    assert main(["--model", str(tmp_path / "missing.zip"), "--env", CARTPOLE]) == 2
    assert "no such file" in capsys.readouterr().err
    assert (
        main(["--model", str(cartpole_zip), "--env", "UDUC/WalkerStand-v0", "--out", str(tmp_path / "w.gif")])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "was not trained on UDUC/WalkerStand-v0" in err


def test_walker_renders_headless_or_skips(tmp_path):
    """A dm_control task through EGL / OSMesa (skipped where neither works)."""
    from stable_baselines3 import SAC

    from sb3_uduc.envs import make_env
    from sb3_uduc.envs.dmc import RenderError

    env = make_env("UDUC/WalkerStand-v0", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        env.render()
    except RenderError as exc:
        pytest.skip(f"no headless OpenGL backend here: {exc}")
    path = tmp_path / "sac.zip"
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, learning_starts=0, buffer_size=10).save(path)
    env.close()
    out = tmp_path / "walker.gif"
    result = record_video(
        path,
        ["UDUC/WalkerStand-v0", "UDUC/WalkerStand-thigh0.4-v0"],
        out,
        steps=2,
        size=(64, 48),
        progress=False,
    )
    assert result["size"] == (128, 48) and result["frames"] == 3 and out.is_file()


def test_the_dispatcher_lists_and_runs_the_command(capsys):
    from sb3_uduc.__main__ import main as dispatch

    assert dispatch(["--help"]) == 0 and "video" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        dispatch(["video", "--help"])
    assert exc.value.code == 0 and "--size WxH" in capsys.readouterr().out


def test_no_render_backend_is_one_line(cartpole_zip, tmp_path, monkeypatch, capsys):
    """Where no OpenGL backend works, the env's RenderError ends the command with one line and exit code 2."""
    import sb3_uduc.video.recording as recording
    from sb3_uduc.envs import make_env
    from sb3_uduc.envs.dmc import RenderError

    class NoGL:
        def __init__(self, env_id, size):
            self.env = make_env(env_id)
            self.metadata = self.env.metadata

        def reset(self, **kw):
            return self.env.reset(**kw)

        def render(self):
            raise RenderError("MuJoCo rendering failed (no EGL,\nno OSMesa)")

        def close(self):
            self.env.close()

    monkeypatch.setattr(recording, "_make_render_env", NoGL)
    assert main(["--model", str(cartpole_zip), "--env", CARTPOLE, "--out", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err
    assert err == "error: MuJoCo rendering failed (no EGL, no OSMesa)\n"
    assert not (tmp_path / "x.gif").exists()


def test_mp4_without_imageio_ffmpeg_fails_before_rendering(cartpole_zip, tmp_path, monkeypatch, capsys):
    import sys

    import sb3_uduc.video.recording as recording

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import raises ImportError

    def never(*args, **kwargs):
        raise AssertionError("rendered before checking the writer")

    monkeypatch.setattr(recording, "record_episodes", never)
    assert main(["--model", str(cartpole_zip), "--env", CARTPOLE, "--out", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and 'pip install -e ".[video]"' in err and "or write a .gif" in err
