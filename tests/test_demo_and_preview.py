"""``animus3d preview`` and ``animus3d animate`` run as a user would, and the demo's config and
entry point (a two-step version of it), on tiny assets at tiny sizes."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

pytest.importorskip("torch")
Image = pytest.importorskip("PIL.Image")

import animus3d_io  # noqa: E402
from animus3d_io.asset import Metadata, SplatAsset  # noqa: E402
from animus3d_io.cli.main import main  # noqa: E402
from animus3d_io.motion import BakedMotion  # noqa: E402
from animus3d_train import demo_preset  # noqa: E402
from animus3d_train.cli import demo  # noqa: E402
from animus3d_train.cli.preview import render_asset_frames  # noqa: E402
from animus3d_train.config import RunConfig  # noqa: E402
from animus3d_train.media import label_rows, mp4_available  # noqa: E402

from ._trainer_scenes import post_and_arm, tiny_config  # noqa: E402

FPS = 10.0


def _gif_frames(path) -> tuple[list[np.ndarray], list[int]]:
    """Every frame of a GIF as RGB arrays, and each frame's delay in ms."""
    frames, delays = [], []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")).copy())
            delays.append(int(im.info.get("duration", 0)))
    return frames, delays


def _moving(n: int = 60, frames: int = 4, step: float = 0.15) -> SplatAsset:
    """The post-and-arm figure sliding sideways ``step`` per frame (its own length is 1)."""
    base = post_and_arm(n)
    offsets = np.zeros((frames, n, 3), np.float32)
    offsets[:, :, 0] = step * np.arange(frames, dtype=np.float32)[:, None]
    motion = BakedMotion(times=np.arange(frames, dtype=np.float64) / FPS, offsets=offsets)
    meta = Metadata(name="slide", frame="RDF", fps=FPS, time_range=(0.0, (frames - 1) / FPS))
    return SplatAsset(base.splats, motion=motion, metadata=meta)


@pytest.mark.parametrize("suffix", [".usda", ".glb"])
def test_preview_of_an_animated_asset_has_one_frame_per_frame_and_they_differ(tmp_path, suffix, capsys):
    asset = _moving()
    src = tmp_path / f"slide{suffix}"
    animus3d_io.save(asset, src)
    out = tmp_path / "slide.gif"
    assert main(["--quiet", "preview", str(src), "-o", str(out), "--size", "32", "--views", "2"]) == 0
    assert "4 frame(s)" in capsys.readouterr().out
    frames, delays = _gif_frames(out)
    assert len(frames) == 4
    assert frames[0].shape == (32, 64, 3)  # two 32² views side by side
    for a, b in zip(frames[:-1], frames[1:]):
        assert np.abs(a.astype(int) - b.astype(int)).max() > 50  # the figure moved
    assert delays == [100] * 4  # the asset's 10 fps


def test_preview_of_a_static_asset_is_still_without_turntable_and_turns_with_it(tmp_path):
    base = post_and_arm(60)
    src = tmp_path / "post.ply"
    animus3d_io.save(base, src)
    loaded = animus3d_io.load(src)
    still, _ = render_asset_frames(loaded, size=24, views=1, turntable=False, frames=3)
    assert still.shape == (3, 24, 24, 3)
    np.testing.assert_array_equal(still[0], still[1])
    np.testing.assert_array_equal(still[0], still[2])
    # the same through the CLI: identical frames (a GIF writer may merge them, so count time)
    out = tmp_path / "still.gif"
    assert (
        main(["--quiet", "preview", str(src), "-o", str(out), "--size", "24", "--no-turntable", "--frames", "3"]) == 0
    )
    frames, delays = _gif_frames(out)
    assert all(np.array_equal(frames[0], f) for f in frames)
    assert sum(delays) == 3 * 120  # 3 frames at the default 8 fps, 12/100 s each (GIF delays are whole 1/100 s)
    # with the turntable (the default for a static asset) the frames change
    turned = tmp_path / "turn.gif"
    assert main(["--quiet", "preview", str(src), "-o", str(turned), "--size", "24", "--frames", "4"]) == 0
    frames, _ = _gif_frames(turned)
    assert len(frames) == 4
    assert not np.array_equal(frames[0], frames[1])


def test_preview_mp4_without_imageio_ffmpeg_says_to_write_a_gif(tmp_path, capsys):
    if mp4_available():
        pytest.skip("imageio-ffmpeg is installed here: .mp4 is supported")
    src = tmp_path / "post.ply"
    animus3d_io.save(post_and_arm(30), src)
    assert main(["--quiet", "preview", str(src), "-o", str(tmp_path / "x.mp4"), "--size", "16"]) == 2
    msg = capsys.readouterr().out
    assert "imageio-ffmpeg" in msg and ".gif" in msg
    assert not (tmp_path / "x.mp4").exists()


def test_label_rows_stacks_rows_under_labels_and_pads_narrow_rows():
    a = np.zeros((2, 10, 20, 3))
    b = np.ones((2, 8, 12, 3))
    out = label_rows([("MSD result", a), ("ground truth", b)], height=12)
    assert out.shape == (2, 12 + 10 + 12 + 8, 20, 3) and out.dtype == np.uint8
    assert (out[:, :12] < 128).any()  # some text was drawn in the first strip
    assert (out[:, 12:22] == 0).all()  # row a, untouched
    assert (out[:, 34:, 12:] == 255).all()  # row b padded white on the right
    with pytest.raises(ValueError, match="different frame counts"):
        label_rows([("a", a), ("b", b[:1])])


def test_animate_cli_with_the_reference_prior_writes_outputs_that_load(tmp_path, capsys):
    src = tmp_path / "post.ply"
    animus3d_io.save(post_and_arm(80), src)
    cfg = tmp_path / "tiny.json"
    tiny_config(iters=3, adapter_iters=2).save(cfg)
    usd, glb = tmp_path / "walk.usda", tmp_path / "walk.glb"
    argv = ["--quiet", "animate", str(src), "--prompt", "a sliding post", "-o", str(usd), "--also", str(glb)]
    argv += ["--prior", "reference", "--config", str(cfg), "--iters", "3", "--frames", "3", "--resolution", "16"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "NOT a video model" in out and "3 MSD steps" in out and "recovery error" in out
    for path in (usd, glb):
        back = animus3d_io.load(path)
        assert back.count == 80
        baked = back.baked_motion()
        assert baked is not None and baked.num_frames == 3
        assert (tmp_path / f"{path.name}.config.json").exists()
    saved = RunConfig.load(tmp_path / "walk.usda.config.json")
    assert saved.train.iters == 3 and saved.train.resolution == 16 and saved.prior == "reference"


def test_demo_config_is_valid_and_is_msd_with_inversion_noise():
    config = demo_preset.demo_config()
    assert RunConfig.from_json(config.to_json()) == config
    g = config.guidance
    assert (g.noise, g.static_branch) == ("inversion", "lora")  # the paper's method, not SDS
    assert config.prior == "reference" and config.train.adapter_iters > 0
    assert demo_preset.demo_config(iters=7).train.iters == 7


def test_demo_entry_point_with_two_steps_writes_everything(tmp_path, capsys):
    args = argparse.Namespace(output=tmp_path / "d", iters=2, motion="sway", preview_size=40, device="cpu", quiet=True)
    assert demo.run(args) == 0
    out = capsys.readouterr().out
    assert "NOT a video model" in out and "relative" in out and "no motion" in out
    d = tmp_path / "d"
    assert animus3d_io.load(d / "figure_animated.usdc").baked_motion().num_frames == 6
    assert animus3d_io.load(d / "figure_animated.glb").count == animus3d_io.load(d / "figure_animated.usdc").count
    assert (d / "figure_animated_frames").exists()
    frames, _ = _gif_frames(d / "preview.gif")
    assert len(frames) == 6
    assert frames[0].shape[1] == 2 * 40  # two views of 40² per row
    assert frames[0].shape[0] > 2 * 40  # two rows (result, ground truth) plus labels
    assert Image.open(d / "loss_curves.png").size[0] > 300
