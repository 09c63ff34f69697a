"""fourdgs interop (issue 10): ``.4dgs`` through the ``fourdgs`` package, and fourdgs's animated USD.

Every file from "the other side" is made in the test by fourdgs 0.6.0 itself (its keyframe-delta
writer, its gaussian-birth writer, its USD and glTF bridges, its PLY converter). Tolerances are the
bounds each file declares in its Quantization record (docs/formats/fourdgs.md).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

fourdgs = pytest.importorskip(
    "fourdgs", reason="fourdgs is not installed (pip install 'animus3d[fourdgs]'); the io-only CI venv may lack it"
)

from fourdgs import keyframe_delta_file as kdf  # noqa: E402
from fourdgs import opcode, records, serialization  # noqa: E402
from fourdgs.convert import convert_ply_sequence, read_ply  # noqa: E402
from fourdgs.keyframe_delta_writer import KeyframeDeltaOptions, Sample  # noqa: E402
from fourdgs.model import GaussianSet  # noqa: E402
from fourdgs.validate import validate as fourdgs_validate  # noqa: E402

import animus3d_io  # noqa: E402
from animus3d_io import BakedMotion, FormatError, OptionError, SplatAsset  # noqa: E402
from animus3d_io.formats import fourdgs_format as F  # noqa: E402
from animus3d_io.transforms import convert_frame  # noqa: E402
from tests.strategies import assets, random_asset  # noqa: E402

C0 = F.SH_C0
EPS32 = float(np.finfo(np.float32).eps)
FD = f"fourdgs {fourdgs.__version__}"


# ----------------------------------------------------------------------------------- helpers
def _save(asset: SplatAsset, path: Path, **options) -> list[str]:
    """Save, returning the warnings' messages (each must be the one loss warning of the writer)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        animus3d_io.save(asset, path, **options)
    messages = [str(w.message) for w in caught]
    assert all(m.startswith(f"{path}: not stored in the .4dgs file: ") for m in messages), messages
    assert len(messages) <= 1, messages
    return messages


def _load_quiet(path: Path, **options) -> SplatAsset:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # our own files read without a warning
        return animus3d_io.load(path, **options)


def _records(data: bytes) -> list:
    return list(serialization.iter_records(data, len(F.MAGIC)))


def _bounds(data: bytes) -> dict[str, float]:
    """The bounds the file declares in its Quantization record, parsed by fourdgs."""
    (quant,) = [records.Quantization.parse(r.content) for r in _records(data) if r.opcode == opcode.QUANTIZATION]
    return {k: float(v) for k, v in quant.bounds.items()}


def _assert_frame(got, want, b: dict[str, float], rgb_want: np.ndarray, what: str) -> None:
    """``got`` (read) against ``want`` (written) within the declared bounds ``b``."""
    scale = np.abs(want.means).max(initial=1.0)
    assert np.abs(got.means - want.means).max(initial=0) <= b["pos"] * (1 + 1e-6) + 4 * EPS32 * scale, what
    log = lambda s: np.log(np.maximum(s.astype(np.float64), 1e-30))  # noqa: E731  σ = 0 is stored as 1e-30
    assert np.abs(log(got.scales) - log(want.scales)).max(initial=0) <= np.log1p(b["scale_rel"]) + 4 * EPS32, what
    dq = np.minimum(np.abs(got.quats - want.quats).max(axis=1), np.abs(got.quats + want.quats).max(axis=1))
    assert dq.max(initial=0) <= 3 * b["rot"], what  # smallest-three: the recomputed component adds up to ~2.7x
    assert np.abs(got.opacities - want.opacities).max(initial=0) <= b["alpha"] + 2 * EPS32, what
    dc = (rgb_want - 0.5) / C0
    assert np.abs(got.sh[:, 0, :] - dc).max(initial=0) <= b["rgb"] / C0 + 1e-5, what


def _expected_refusal(means: np.ndarray, scales: np.ndarray) -> str | None:
    """The writer's documented refusal of a scene fourdgs's position grid cannot hold, or None."""
    median = float(np.median(scales))
    if median == 0:
        return "the median σ is 0"
    pitch = 2 * 0.02 * median  # profile fine: the position bound is 0.02 x the median σ
    span = float(np.max(means.max(axis=0) - means.min(axis=0)))
    return "bins of the 'fine' grid" if span / pitch >= 2.0**30 * (1 - 1e-6) else None


def _samples(n: int, frames: int, seed: int, varying_colour: bool = False) -> list[Sample]:
    """fourdgs keyframe-delta samples, made with fourdgs's own model classes (ids 0..n-1, 24 fps)."""
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(n, 3))
    colour = rng.uniform(0.1, 0.9, (n, 4))
    out = []
    for k in range(frames):
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        if varying_colour:
            colour = rng.uniform(0.1, 0.9, (n, 4))
        g = GaussianSet(
            positions=(base + 0.1 * k).astype(np.float32),
            scales=np.exp(rng.uniform(-4, -1, (n, 3))).astype(np.float32),
            rotations=q.astype(np.float32),
            colors=colour.astype(np.float32),
            motions=np.zeros((n, 3), np.float32),
            mu_t=np.full(n, k / 24, np.float32),
            sigma_t=np.full(n, 1e6, np.float32),
            win_lo=np.zeros(n),
            win_hi=np.full(n, np.inf),
        )
        out.append(Sample(t0=k / 24, ids=np.arange(n), gaussians=g))
    return out


# ----------------------------------------------------------------------------------- round trips
def test_animated_round_trip_keeps_frames_times_and_fps_within_the_declared_bounds(tmp_path):
    asset = random_asset(seed=1, n=40, sh_degree=2, frames=6)
    path = tmp_path / "walk.4dgs"
    (message,) = _save(asset, path)
    assert "SH degree 2 → 0: the 24 coefficients per splat above degree 0" in message
    assert "the canonical (rest) splats, which differ from frame 0" in message and "metadata name 'random'" in message
    back = _load_quiet(path)
    data = path.read_bytes()
    b = _bounds(data)
    assert b["pos"] == pytest.approx(
        0.02 * np.median(np.stack([asset.motion.frame_splats(k, asset.splats).scales for k in range(6)])), rel=1e-6
    )
    assert isinstance(back.motion, BakedMotion) and back.motion.num_frames == 6
    np.testing.assert_array_equal(back.motion.times, asset.motion.times)  # exact: chunk times are f64
    assert back.metadata.fps == 24.0 and back.metadata.frame.code == "RDF" and back.splats.sh_degree == 0
    assert back.motion.changing == ("means", "quats", "scales", "opacities")
    rgb = np.clip(0.5 + C0 * asset.splats.sh[:, 0].astype(np.float64), 0, 1)
    for k in range(6):
        _assert_frame(
            back.motion.frame_splats(k, back.splats), asset.motion.frame_splats(k, asset.splats), b, rgb, f"frame {k}"
        )


def test_static_round_trip_keeps_sh_bands_frame_units_name_and_order(tmp_path):
    asset = random_asset(seed=2, n=50, sh_degree=3)
    asset = asset.replace(
        metadata=asset.metadata.replace(
            frame="RUB", meters_per_unit=0.01, color_space="lin_rec709_display", provenance={"tool": "test", "n": 3}
        )
    )
    path = tmp_path / "still.4dgs"
    assert _save(asset, path) == []  # a static scene holds everything (quantised)
    back = _load_quiet(path)
    b = _bounds(path.read_bytes())
    md = back.metadata
    assert (md.name, md.frame.code, md.meters_per_unit, md.color_space) == ("random", "RUB", 0.01, "lin_rec709_display")
    assert md.provenance["tool"] == "test" and md.provenance["n"] == 3 and md.provenance["format"] == "fourdgs"
    assert back.motion is None and back.splats.sh_degree == 3
    rgb = np.clip(0.5 + C0 * asset.splats.sh[:, 0].astype(np.float64), 0, 1)
    _assert_frame(back.splats, asset.splats, b, rgb, "static")  # row by row: the order is kept
    assert np.abs(back.splats.sh[:, 1:] - asset.splats.sh[:, 1:]).max() <= 4 / 255 + 1e-6  # half of 8/255
    header = fourdgs.read(path.read_bytes()).header
    assert header.attributes["coordinate_system"] == "y-up-right-handed" and header.sh_degree == 3


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(asset=assets(animated=True, max_n=8, max_frames=4))
def test_random_animated_assets_round_trip_or_are_refused_as_documented(asset, tmp_path):
    path = tmp_path / "h.4dgs"
    path.unlink(missing_ok=True)  # tmp_path is shared by the examples
    baked = convert_frame(asset, "RDF").motion
    canon = convert_frame(asset, "RDF").splats
    frames = [baked.frame_splats(k, canon) for k in range(baked.num_frames)]
    refusal = _expected_refusal(np.concatenate([f.means for f in frames]), np.concatenate([f.scales for f in frames]))
    if refusal is not None:
        with pytest.raises(FormatError, match=re.escape(refusal)):
            _save(asset, path)
        assert not path.exists()
        return
    _save(asset, path)
    back = _load_quiet(path)
    b = _bounds(path.read_bytes())
    np.testing.assert_array_equal(back.motion.times, baked.times - baked.times[0])
    rgb = np.clip(0.5 + C0 * canon.sh[:, 0].astype(np.float64), 0, 1)
    for k, want in enumerate(frames):
        _assert_frame(back.motion.frame_splats(k, back.splats), want, b, rgb, f"frame {k}")


def _sized(asset: SplatAsset) -> st.SearchStrategy[SplatAsset]:
    """``asset`` with σ in [1e-3, 10]: most of ``assets()``'s scenes have a median σ of 0 (refused, see above)."""
    shape = asset.splats.scales.shape
    return hnp.arrays(np.float32, shape, elements=st.floats(float(np.float32(1e-3)), 10, width=32)).map(
        lambda sc: asset.replace(splats=asset.splats.replace(scales=sc))
    )


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(asset=assets(animated=False, max_n=8).flatmap(_sized))
def test_random_static_assets_round_trip_or_are_refused_as_documented(asset, tmp_path):
    path = tmp_path / "h.4dgs"
    path.unlink(missing_ok=True)  # tmp_path is shared by the examples
    s = asset.splats
    refusal = _expected_refusal(s.means, s.scales)
    if refusal is not None:
        with pytest.raises(FormatError, match=re.escape(refusal)):
            _save(asset, path)
        return
    messages = _save(asset, path)
    assert bool(messages) == bool(
        s.extras
        or np.any(np.abs(s.sh[:, 1:]) > 4)
        or np.any(np.abs(0.5 + C0 * s.sh[:, 0].astype(np.float64) - 0.5) > 0.5)
    )
    back = _load_quiet(path)
    b = _bounds(path.read_bytes())
    assert (back.metadata.frame, back.metadata.color_space, back.metadata.name) == (
        asset.metadata.frame,
        asset.metadata.color_space,
        asset.metadata.name,
    )
    rgb = np.clip(0.5 + C0 * s.sh[:, 0].astype(np.float64), 0, 1)
    _assert_frame(back.splats, s, b, rgb, "static")
    assert np.abs(back.splats.sh[:, 1:] - np.clip(s.sh[:, 1:], -4, 4)).max(initial=0) <= 4 / 255 + 1e-6


def test_a_motion_field_is_baked_and_the_warning_says_so(tmp_path):
    from animus3d_io.field import FieldDrivenMotion, MotionField, MotionFieldConfig
    from animus3d_io.field.config import GridConfig

    base = random_asset(seed=4, n=12, sh_degree=0, name="")
    config = MotionFieldConfig(
        bounds_min=(-3, -3, -3),
        bounds_max=(3, 3, 3),
        time_range=(0.0, 0.5),
        grid=GridConfig(resolution=(4, 4, 4, 3), multires=(1,), features=2),
    )
    rng = np.random.default_rng(0)
    initial = MotionField.initial(config, seed=0)
    field = MotionField(
        config, {k: (v + rng.normal(0, 0.3, v.shape)).astype(np.float32) for k, v in initial.arrays.items()}
    )
    asset = base.replace(
        motion=FieldDrivenMotion(field), metadata=base.metadata.replace(fps=8.0, time_range=(0.0, 0.5))
    )
    path = tmp_path / "field.4dgs"
    (message,) = _save(asset, path)
    assert "the 'field' motion, stored as 5 baked frames (8 fps)" in message
    back = _load_quiet(path)
    want = asset.baked_motion()
    assert np.abs(want.offsets).max() > 1e-3  # the field moves the splats
    b = _bounds(path.read_bytes())
    np.testing.assert_array_equal(back.motion.times, want.times)
    rgb = np.clip(0.5 + C0 * base.splats.sh[:, 0].astype(np.float64), 0, 1)
    for k in range(5):
        _assert_frame(
            back.motion.frame_splats(k, back.splats), want.frame_splats(k, asset.splats), b, rgb, f"frame {k}"
        )


def test_on_loss_error_refuses_and_lists_what_would_be_lost(tmp_path):
    asset = random_asset(seed=6, n=5, sh_degree=1, frames=2, extras=True)
    asset = asset.replace(metadata=asset.metadata.replace(meters_per_unit=0.5))
    path = tmp_path / "strict.4dgs"
    with pytest.raises(FormatError) as caught:
        animus3d_io.save(asset, path, on_loss="error")
    text = str(caught.value)
    assert text.startswith(
        f"{path}: the .4dgs file cannot hold all of the asset: the per-splat extras "
        "['filter_3D', 'red']; the canonical (rest) splats"
    )
    assert "metadata meters_per_unit 0.5 (the values stay in the asset's units; reading assumes 1)" in text
    assert text.endswith("(on_loss='warn' writes it anyway)") and not path.exists()


def test_a_start_time_other_than_zero_is_shifted_with_a_warning(tmp_path):
    asset = random_asset(seed=7, n=6, sh_degree=0, frames=3, name="")
    asset = asset.replace(motion=BakedMotion(times=asset.motion.times + 2.0, offsets=asset.motion.offsets))
    (message,) = _save(asset, tmp_path / "late.4dgs")
    assert "the start time 2 s (a keyframe-delta timeline starts at 0: frame times are shifted by -2 s)" in message
    back = _load_quiet(tmp_path / "late.4dgs")
    np.testing.assert_array_equal(back.motion.times, asset.motion.times - 2.0)


def test_writer_refuses_a_scene_whose_median_sigma_is_zero(tmp_path):
    asset = random_asset(seed=8, n=5, sh_degree=0)
    asset = asset.replace(splats=asset.splats.replace(scales=np.zeros((5, 3), np.float32)))
    path = tmp_path / "flat.4dgs"
    with pytest.raises(FormatError) as caught:
        animus3d_io.save(asset, path)
    assert str(caught.value) == (
        f"{path}: property 'scales': value 0.0: the median σ is 0, and fourdgs derives its "
        "position grid from it (pitch 2·k·median σ), so no position could be stored"
    )


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"profile": "ultra"}, "value 'ultra': 4dgs option profile: must be one of ['fine', 'default', 'coarse']"),
        ({"keyframe_every": "0"}, "value 0: 4dgs option keyframe_every: must be an integer in 1..1000000"),
        ({"on_loss": "ignore"}, "value 'ignore': 4dgs option on_loss: must be one of ['warn', 'error']"),
        (
            {"keyframes": "2"},
            "unknown 4dgs writer option(s) ['keyframes'] (keyframes='2'; did you mean 'keyframe_every'?)",
        ),
    ],
)
def test_writer_options_are_checked(options, message, tmp_path):
    path = tmp_path / "o.4dgs"
    with pytest.raises(OptionError) as caught:
        animus3d_io.save(random_asset(seed=0, n=3, frames=2), path, **options)
    assert str(caught.value) == (
        f"{path}: {message}; valid 4dgs writer options: profile (fine|default|coarse, "
        "default fine), keyframe_every (int, default 8), delta_mode (chained|keyframe, "
        "default chained), on_loss (warn|error, default warn)"
    )


def test_profiles_and_keyframe_cadence_reach_the_file(tmp_path):
    asset = random_asset(seed=9, n=20, sh_degree=0, frames=5, name="")
    for profile, keyframe_every, mode in (("coarse", 2, "keyframe"), ("default", 1, "chained")):
        path = tmp_path / f"{profile}.4dgs"
        _save(asset, path, profile=profile, keyframe_every=keyframe_every, delta_mode=mode)
        decoded = kdf.decode_streamed(path.read_bytes())
        assert decoded.header.profile == profile
        kinds = [c.kind for c in decoded.chunks]
        assert kinds == ([0, 1, 0, 1, 0] if keyframe_every == 2 else [0] * 5)
        assert all(c.delta_mode == 0 for c in decoded.chunks if c.kind)  # DELTA_MODE_KEYFRAME
        b = _bounds(path.read_bytes())
        back = _load_quiet(path)
        rgb = np.clip(0.5 + C0 * asset.splats.sh[:, 0].astype(np.float64), 0, 1)
        for k in range(5):
            _assert_frame(
                back.motion.frame_splats(k, back.splats), asset.motion.frame_splats(k, asset.splats), b, rgb, profile
            )


# ----------------------------------------------------------------------------------- fourdgs reads ours
def test_fourdgs_validates_and_decodes_our_keyframe_delta_file_both_ways(tmp_path):
    """Compatibility cell (.4dgs row): fourdgs's validator is clean; its streamed and indexed decoders
    agree with each other and with our reader; its animated USD export of our file plays our frames."""
    asset = random_asset(seed=10, n=30, sh_degree=0, frames=4, name="")
    path = tmp_path / "ours.4dgs"
    _save(asset, path)
    data = path.read_bytes()
    report = fourdgs_validate(data)
    assert report.ok and report.findings == []
    streamed = kdf.decode_streamed(data)
    indexed, index = kdf.decode_indexed(data)
    assert kdf.states_json(streamed) == kdf.states_json(indexed) and len(index) == 4
    ours = _load_quiet(path)
    for k, chunk in enumerate(indexed.chunks):
        state = kdf.reconstruct_at(chunk.state, indexed.grids, chunk.t0)
        mine = ours.motion.frame_splats(k, ours.splats)
        np.testing.assert_array_equal(state["ids"], np.arange(30))
        np.testing.assert_allclose(mine.means, state["centers"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(mine.quats, state["rotations"][:, [3, 0, 1, 2]], rtol=0, atol=1e-7)
        np.testing.assert_allclose(mine.opacities, state["opacity"], rtol=0, atol=1e-7)
    usd = tmp_path / "ours_by_fourdgs.usda"
    fourdgs.usd.to_usd_keyframe_delta(str(usd), data, coordinate_system="y-up-right-handed", fps=24.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # colours do not change: the time-sampled SH are all equal
        played = animus3d_io.load(usd)
    assert played.motion.num_frames == 5  # frames 0..3, plus fourdgs's sample at t = duration holding frame 3
    np.testing.assert_allclose(played.motion.times, np.arange(5) / 24)
    for k in range(5):
        np.testing.assert_allclose(
            played.motion.frame_splats(k, played.splats).means,
            ours.motion.frame_splats(min(k, 3), ours.splats).means,
            rtol=0,
            atol=1e-6,
        )


def test_fourdgs_reads_our_static_file_in_our_order(tmp_path):
    asset = random_asset(seed=11, n=25, sh_degree=2)
    path = tmp_path / "still.4dgs"
    _save(asset, path)
    data = path.read_bytes()
    assert fourdgs_validate(data).ok
    scene = fourdgs.read(data, recover_truncated=False)
    g = scene.gaussians
    order = np.argsort(g.source_index)
    b = _bounds(data)
    assert np.abs(g.positions[order] - asset.splats.means).max() <= b["pos"] * (1 + 1e-6)
    assert g.sh_degree == 2 and g.sh.shape == (25, 24)
    np.testing.assert_array_equal(np.isinf(g.sigma_t), True)  # never fades: present at every instant


# ----------------------------------------------------------------------------------- we read fourdgs's
def test_a_keyframe_delta_file_fourdgs_wrote_from_a_ply_sequence_loads_with_the_right_values(tmp_path):
    """fourdgs's own PLY parser and keyframe-delta writer, with its defaults (profile 'default', a keyframe
    every 8 samples); our reader gives the PLY sequence's frames within the file's bounds."""
    seq = random_asset(seed=12, n=30, sh_degree=0, frames=10, name="")
    folder = tmp_path / "seq"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        animus3d_io.save(seq, folder)
    frames = animus3d_io.load(folder)
    samples = []
    for k in range(10):
        f = read_ply(str(folder / f"frame_{k:04d}.ply")).fields
        rot = np.stack([f["rot_1"], f["rot_2"], f["rot_3"], f["rot_0"]], axis=1)
        rgb = np.clip(np.stack([f[f"f_dc_{c}"] for c in range(3)], axis=1) * C0 + 0.5, 0, 1)
        alpha = 1 / (1 + np.exp(-f["opacity"]))
        n = len(f["x"])
        g = GaussianSet(
            positions=np.stack([f["x"], f["y"], f["z"]], axis=1).astype(np.float32),
            scales=np.exp(np.stack([f[f"scale_{i}"] for i in range(3)], axis=1)).astype(np.float32),
            rotations=(rot / np.linalg.norm(rot, axis=1, keepdims=True)).astype(np.float32),
            colors=np.concatenate([rgb, alpha[:, None]], axis=1).astype(np.float32),
            motions=np.zeros((n, 3), np.float32),
            mu_t=np.full(n, k / 24, np.float32),
            sigma_t=np.full(n, 1e6, np.float32),
            win_lo=np.zeros(n),
            win_hi=np.full(n, np.inf),
        )
        samples.append(Sample(t0=k / 24, ids=np.arange(n), gaussians=g))
    path = tmp_path / "theirs.4dgs"
    path.write_bytes(kdf.write_sequence(samples, 10 / 24, kd=KeyframeDeltaOptions()))
    back = _load_quiet(path)
    b = _bounds(path.read_bytes())
    assert back.metadata.fps == 24.0 and back.metadata.frame.code == "RDF" and back.motion.num_frames == 10
    assert back.metadata.provenance["library"] == "4dgs keyframe-delta reference"
    np.testing.assert_allclose(back.motion.times, np.arange(10) / 24, rtol=0, atol=1e-15)
    rgb = np.clip(0.5 + C0 * frames.splats.sh[:, 0].astype(np.float64), 0, 1)
    for k in range(10):
        _assert_frame(
            back.motion.frame_splats(k, back.splats), frames.motion.frame_splats(k, frames.splats), b, rgb, f"frame {k}"
        )


def test_a_static_file_from_fourdgs_usd_importer_loads_with_its_sh_frame_and_colour_space(tmp_path):
    """fourdgs's from-usd path (``from_usd`` then ``write`` with scene_profile 'baked', as its CLI does):
    its gaussian order is its own, so splats are matched by position."""
    asset = random_asset(seed=13, n=20, sh_degree=1)
    usd = tmp_path / "still.usda"
    animus3d_io.save(asset, usd)
    source = animus3d_io.load(usd)  # RUB, as the USD holds it
    imported = fourdgs.from_usd(str(usd))
    path = tmp_path / "from_usd.4dgs"
    fourdgs.write(
        str(path),
        imported.gaussians,
        0.0,
        options=fourdgs.WriteOptions(scene_profile="baked", metadata=imported.metadata),
    )
    back = _load_quiet(path)
    assert (back.metadata.frame.code, back.metadata.color_space) == ("RUB", "lin_rec709_display")
    assert back.motion is None and back.splats.sh_degree == 1 and back.count == 20
    b = _bounds(path.read_bytes())
    match = np.argmin(np.linalg.norm(back.splats.means[:, None] - source.splats.means[None], axis=2), axis=1)
    assert sorted(match) == list(range(20))
    want = source.splats
    want = want.replace(
        means=want.means[match],
        quats=want.quats[match],
        scales=want.scales[match],
        opacities=want.opacities[match],
        sh=want.sh[match],
    )
    rgb = np.clip(0.5 + C0 * want.sh[:, 0].astype(np.float64), 0, 1)
    _assert_frame(back.splats, want, b, rgb, "from_usd")
    assert np.abs(back.splats.sh[:, 1:] - want.sh[:, 1:]).max() <= 4 / 255 + 1e-6


def test_colour_that_changes_between_keyframes_keeps_frame_0_or_is_refused(tmp_path):
    path = tmp_path / "colour.4dgs"
    samples = _samples(6, 3, seed=14, varying_colour=True)
    path.write_bytes(kdf.write_sequence(samples, 3 / 24))
    with pytest.warns(UserWarning) as caught:
        asset = animus3d_io.load(path)
    (w,) = caught
    assert str(w.message).startswith(f"{path}: the colour changes over time in 2 of 3 frames (largest change ")
    assert str(w.message).endswith(
        "the first frame's colour is kept for every frame (first difference: chunk 1 "
        f"(byte {kdf.decode_streamed(path.read_bytes()).chunks[1].offset}, t0 "
        f"{1 / 24!r} s), row 0)"
    )
    rgb0 = kdf.reconstruct_at(
        kdf.decode_streamed(path.read_bytes()).chunks[0].state, kdf.decode_streamed(path.read_bytes()).grids, 0.0
    )["rgb"]
    np.testing.assert_allclose(asset.splats.sh[:, 0], (rgb0 - 0.5) / C0, atol=1e-6)
    with pytest.raises(
        FormatError, match=re.escape("(read with varying='canonical' to keep the first frame's colour)")
    ) as caught:
        animus3d_io.load(path, varying="error")
    assert caught.value.attribute == "rgb" and caught.value.index == 0


# ----------------------------------------------------------------------------------- malformed input
def _kd_bytes(tmp_path: Path) -> bytes:
    path = tmp_path / "good.4dgs"
    _save(random_asset(seed=5, n=8, sh_degree=0, frames=3, name=""), path)
    return path.read_bytes()


def _born(tmp_path: Path) -> bytes:
    samples = _samples(4, 2, seed=15)
    g = samples[1].gaussians
    grow = lambda a: np.concatenate([a, a[:1]])  # noqa: E731
    samples[1] = Sample(
        t0=samples[1].t0,
        ids=np.arange(5),
        gaussians=GaussianSet(
            **{
                k: grow(getattr(g, k))
                for k in (
                    "positions",
                    "scales",
                    "rotations",
                    "colors",
                    "motions",
                    "mu_t",
                    "sigma_t",
                    "win_lo",
                    "win_hi",
                )
            }
        ),
    )
    return kdf.write_sequence(samples, 2 / 24)


def _birth_file(tmp_path: Path, **write_options) -> bytes:
    """A gaussian-birth file written by fourdgs's own writer (a static scene unless told otherwise)."""
    samples = _samples(5, 1, seed=16)
    g = samples[0].gaussians
    g.sigma_t = np.full(5, np.inf, np.float32)
    path = tmp_path / "birth.4dgs"
    fourdgs.write(str(path), g, 0.0, options=fourdgs.WriteOptions(**write_options))
    return path.read_bytes()


def _moving_birth(tmp_path: Path) -> bytes:
    """fourdgs's own PLY-sequence converter: gaussian-birth, one slot per frame, fitted velocities."""
    folder = tmp_path / "plys"
    folder.mkdir()
    seq = random_asset(seed=17, n=6, sh_degree=0, frames=2, name="")
    for k in range(2):
        animus3d_io.save(seq.replace(motion=None, splats=seq.motion.frame_splats(k, seq.splats)), folder / f"f{k}.ply")
    g, duration = convert_ply_sequence(str(folder), fps=24)
    path = tmp_path / "moving.4dgs"
    fourdgs.write(str(path), g, duration)
    return path.read_bytes()


def _chunk_bytes_flipped(d: bytes) -> bytes:
    chunk = next(r for r in _records(d) if r.opcode == opcode.CHUNK)
    at = chunk.offset + 60
    return d[:at] + bytes(b ^ 0xFF for b in d[at : at + 30]) + d[at + 30 :]


def _cut_in_record(d: bytes) -> bytes:
    return d[: _records(d)[4].offset + 9 + 10]  # 10 bytes into the content of the first DeltaChunk


def _in_record_message(d: bytes) -> str:
    r = _records(_kd_bytes_cached)[4]
    return (
        f"{FD} refused it while reading its records: TruncatedFile: need {len(r.content)} bytes at offset "
        f"{r.offset + 9}, 10 remain"
    )


def _boundary_message(d: bytes) -> str:
    stats = _records(d)[-1]
    return (
        f"element 'byte {len(d)}': truncated: the file ({len(d)} bytes) ends after the Statistics record at byte "
        f"{stats.offset}, with no Footer record and closing magic"
    )


def _no_magic_message(d: bytes) -> str:
    footer = _records(d)[-1]
    return (
        f"element 'byte {len(d)}': value b'': truncated or damaged: the 0 byte(s) after the Footer record (at "
        f"byte {footer.offset}) are not the closing magic b'\\x894DGS1\\r\\n'"
    )


def _born_message(d: bytes) -> str:
    chunk = kdf.decode_streamed(d).chunks[1]
    return (
        f"element 'chunk 1 (byte {chunk.offset}, t0 {1 / 24!r} s)': property 'gaussian_id': value 4: 1 gaussian "
        "id(s) born and 0 gone relative to chunk 0 (first: id 4); a SplatAsset holds the same N splats in every "
        "frame"
    )


_kd_bytes_cached = b""

# (case, make(good keyframe-delta bytes, tmp_path) -> bad bytes, message after "<path>: " given the bad bytes)
MALFORMED = [
    (
        "empty file",
        lambda d, t: b"",
        lambda b: f"{FD} refused it while reading its records: TruncatedFile: file is shorter than the magic",
    ),
    (
        "wrong magic",
        lambda d, t: b"\x894DGX1\r\n" + d[8:],
        lambda b: (
            f"{FD} refused it while reading its records: UnsupportedVersion: not a 4dgs file (bad magic) "
            "(refusal 'magic-mismatch')"
        ),
    ),
    (
        "future major version",
        lambda d, t: b"\x894DGS2\r\n" + d[8:],
        lambda b: (
            f"{FD} refused it while reading its records: UnsupportedVersion: 4dgs major version b'2' is not "
            "supported by this reader (refusal 'unsupported-major-version')"
        ),
    ),
    ("truncated in a record", lambda d, t: _cut_in_record(d), _in_record_message),
    ("truncated at a record boundary", lambda d, t: d[: _records(d)[-1].offset], _boundary_message),
    ("no closing magic", lambda d, t: d[:-8], _no_magic_message),
    (
        "corrupt chunk stream",
        lambda d, t: _chunk_bytes_flipped(d),
        lambda b: re.compile(
            re.escape(f"{FD} refused it while decoding its keyframe-delta chunks: MalformedFile: ")
            + r"attribute \d+ declares \d+ bytes, past the \d+ cap"
        ),
    ),
    ("gaussians born", lambda d, t: _born(t), _born_message),
    (
        "reserved temporal model",
        lambda d, t: _birth_file(t, temporal_model="deformation-field"),
        lambda b: (
            "element 'Header': property 'temporal_model': value 'deformation-field': temporal model "
            f"'deformation-field' is not one {FD} implements (keyframe-delta, gaussian-birth)"
        ),
    ),
    (
        "unknown coordinate system",
        lambda d, t: _birth_file(t, metadata={"coordinate_system": "x-up-left-handed"}),
        lambda b: (
            "element 'Header': property \"attributes['coordinate_system']\": value 'x-up-left-handed': unknown "
            "coordinate system; known: ['y-up-right-handed', 'z-up-right-handed']"
        ),
    ),
    (
        "bad units",
        lambda d, t: _birth_file(t, metadata={"meters_per_unit": "-2"}),
        lambda b: "element 'Header': property 'attributes.meters_per_unit': value -2.0: must be a number in (0, 1e+06]",
    ),
    (
        "moving gaussian-birth scene",
        lambda d, t: _moving_birth(t),
        lambda b: re.compile(
            r"element 'gaussian-birth': row \d+: property 'motions': value \[.*\]: 6 of 12 gaussians "
            r"move: a gaussian-birth scene gives each gaussian its own lifetime and the writer "
            r"reorders them, so they are not N splats with per-frame motion; animus3d_io reads static "
            r"gaussian-birth scenes and keyframe-delta files"
        ),
    ),
]


@pytest.mark.parametrize(("case", "make", "message"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_input_gives_the_located_error(case, make, message, tmp_path):
    global _kd_bytes_cached
    good = _kd_bytes_cached = _kd_bytes(tmp_path)
    path = tmp_path / "bad.4dgs"
    bad = make(good, tmp_path)
    path.write_bytes(bad)
    with pytest.raises(FormatError) as caught:
        animus3d_io.load(path, format="fourdgs")
    text, expected = str(caught.value), message(bad)
    if isinstance(expected, re.Pattern):
        assert expected.fullmatch(text.removeprefix(f"{path}: ")), text
    else:
        assert text == f"{path}: {expected}"


def test_a_future_version_is_detected_as_ours_and_named(tmp_path):
    path = tmp_path / "v2.bin"  # no suffix to go by: the magic picks the format
    path.write_bytes(b"\x894DGS2\r\n" + _kd_bytes(tmp_path)[8:])
    with pytest.raises(FormatError, match=re.escape("4dgs major version b'2' is not supported")):
        animus3d_io.load(path)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"varying": "keep"}, "value 'keep': 4dgs option varying: must be one of ['canonical', 'error']"),
        (
            {"assume_frame": "XYZ"},
            "value 'XYZ': 4dgs option assume_frame: expected a coordinate frame code such as RDF or RUB or none",
        ),
        (
            {"assume_frames": "RUB"},
            "unknown 4dgs reader option(s) ['assume_frames'] (assume_frames='RUB'; did you mean 'assume_frame'?)",
        ),
    ],
)
def test_reader_options_are_checked(options, message, tmp_path):
    path = tmp_path / "o.4dgs"
    path.write_bytes(_kd_bytes(tmp_path))
    with pytest.raises(OptionError) as caught:
        animus3d_io.load(path, **options)
    text = str(caught.value)
    assert text.startswith(f"{path}: {message}") and text.endswith(
        "; valid 4dgs reader options: assume_frame (frame|none, default none), varying (canonical|error, default "
        "canonical)"
    )


def test_frame_option_overrides_and_validate_and_info_hooks(tmp_path):
    path = tmp_path / "o.4dgs"
    path.write_bytes(_kd_bytes(tmp_path))
    assert _load_quiet(path, assume_frame="RUB").metadata.frame.code == "RUB"
    assert F.validate_file(path) == []
    rows = F.describe(path)
    assert rows["4dgs model"] == "keyframe-delta, 8 gaussian ids, 0.125 s, SH degree 0"
    assert rows["4dgs writer"] == f"{F.LIBRARY} (Header profile fine)"
    bad = tmp_path / "bad.4dgs"
    bad.write_bytes(_born(tmp_path)[:-8])
    assert F.validate_file(bad)[0].severity == "error"


# ----------------------------------------------------------------------------------- fourdgs's animated USD
def test_fourdgs_animated_usd_with_time_sampled_sh_loads_with_the_documented_warning(tmp_path):
    """fourdgs's to_usd_keyframe_delta time-samples the SH; colours that change keep the first sample's SH."""
    pytest.importorskip("pxr", reason="usd-core is not installed")
    samples = _samples(7, 4, seed=18, varying_colour=True)
    data = kdf.write_sequence(samples, 4 / 24)
    usd = tmp_path / "fourdgs_anim.usda"
    fourdgs.usd.to_usd_keyframe_delta(str(usd), data, coordinate_system="z-up-right-handed", fps=24.0)
    with pytest.warns(UserWarning) as caught:
        asset = animus3d_io.load(usd)
    (w,) = [x for x in caught if "time-sampled" in str(x.message)]
    assert re.fullmatch(
        re.escape(
            f"{usd}: /GaussianSplats: radiance:sphericalHarmonicsCoefficients is time-sampled and 4 of 5 "
            "samples differ from its first time sample (time code 0) (first at time code 1, by up to "
        )
        + r"[0-9.]+"
        + re.escape(
            "); a baked motion holds no per-frame colour, so every frame keeps the SH of the "
            "first time sample (time code 0)"
        ),
        str(w.message),
    ), str(w.message)
    decoded = kdf.decode_streamed(data)
    assert asset.count == 7 and asset.motion.num_frames == 5 and asset.metadata.frame.code == "RFU"
    np.testing.assert_allclose(asset.motion.times, np.arange(5) / 24)
    for k in range(5):
        state = kdf.render_at(decoded, k / 24)
        frame = asset.motion.frame_splats(k, asset.splats)
        np.testing.assert_allclose(frame.means, state["centers"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(frame.opacities, np.clip(state["opacity"], 0, 1), rtol=0, atol=1e-7)
    rgb0 = kdf.render_at(decoded, 0.0)["rgb"]
    np.testing.assert_allclose(asset.splats.sh[:, 0], (rgb0 - 0.5) / C0, rtol=0, atol=1e-5)


def test_fourdgs_animated_usd_with_constant_colour_loads_without_a_warning(tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed")
    data = kdf.write_sequence(_samples(5, 3, seed=19), 3 / 24)
    usd = tmp_path / "steady.usdc"
    fourdgs.usd.to_usd_keyframe_delta(str(usd), data, coordinate_system="y-up-right-handed", fps=24.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        asset = animus3d_io.load(usd)
    assert asset.motion.num_frames == 4 and asset.metadata.frame.code == "RUB"
    rgb = kdf.render_at(kdf.decode_streamed(data), 0.0)["rgb"]
    np.testing.assert_allclose(asset.splats.sh[:, 0], (rgb - 0.5) / C0, rtol=0, atol=1e-5)


# ----------------------------------------------------------------------------------- fourdgs on our outputs
@pytest.fixture(scope="module")
def outputs(tmp_path_factory) -> dict[str, object]:
    """One animated asset (N=12, 3 frames at 24 fps, SH 1) in each of our outputs."""
    folder = tmp_path_factory.mktemp("ours")
    asset = random_asset(seed=3, n=12, sh_degree=1, frames=3)
    out = {"asset": folder / "asset.usdc", "rub": convert_frame(asset, "RUB")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (folder / "ply").mkdir()
        animus3d_io.save(asset.replace(motion=None), folder / "ply" / "one.ply")
        animus3d_io.save(asset, folder / "seq")
        animus3d_io.save(asset, out["asset"])
        animus3d_io.save(asset, folder / "flipbook.glb", animation="flipbook")
        animus3d_io.save(asset, folder / "morph.glb", animation="morph")
    out.update(ply=folder / "ply", seq=folder / "seq", flipbook=folder / "flipbook.glb", morph=folder / "morph.glb")
    return out


def test_fourdgs_converts_our_ply_exactly(outputs):
    """Compatibility cell (PLY): fourdgs's PLY-sequence converter takes our PLY as one frame, values exact."""
    ply = animus3d_io.load(outputs["ply"] / "one.ply")
    g, duration = convert_ply_sequence(str(outputs["ply"]), fps=24)
    assert g.count == 12 and g.sh_degree == 1 and duration == pytest.approx(1 / 24)
    np.testing.assert_array_equal(g.positions, ply.splats.means)
    np.testing.assert_allclose(g.colors[:, :3], np.clip(0.5 + C0 * ply.splats.sh[:, 0], 0, 1), atol=1e-6)


def test_fourdgs_takes_the_canonical_of_our_ply_sequence_as_an_extra_frame(outputs):
    """Compatibility cell (PLY sequence): fourdgs ignores sequence.json and converts every .ply by name, so
    canonical.ply becomes frame 0 and the asset's 3 frames become slots 1..3."""
    seq = animus3d_io.load(outputs["seq"])
    g, duration = convert_ply_sequence(str(outputs["seq"]), fps=24)
    assert g.count == 12 * 4 and duration == pytest.approx(4 / 24)
    slots = np.unique(g.win_lo)
    assert len(slots) == 4
    np.testing.assert_array_equal(g.positions[g.win_lo == slots[0]], seq.splats.means)  # the canonical first
    np.testing.assert_array_equal(g.positions[g.win_lo == slots[1]], seq.motion.frame_splats(0, seq.splats).means)


def test_fourdgs_imports_only_the_rest_pose_of_our_animated_usd(outputs):
    """Compatibility cell (USD): from_usd reads the splat prim's default values (our canonical), ignores the
    time samples and the Points fallback, and labels the colour space linear."""
    imported = fourdgs.from_usd(str(outputs["asset"]))
    g = imported.gaussians
    assert g.count == 12 and g.sh_degree == 1
    np.testing.assert_allclose(np.sort(g.positions, axis=0), np.sort(outputs["rub"].splats.means, axis=0), atol=1e-6)
    assert imported.metadata["coordinate_system"] == "y-up-right-handed"
    assert imported.metadata["color_space"] == "linear-rec709-display"  # ours is sRGB: fourdgs does not read it


def test_fourdgs_refuses_our_flipbook_glb(outputs):
    """Compatibility cell (glTF flipbook): the hidden frames' zero scale is refused as a degenerate transform."""
    with pytest.raises(fourdgs.MalformedFile, match="has a degenerate transform; its column lengths are"):
        fourdgs.from_gltf(str(outputs["flipbook"]))


def test_fourdgs_imports_the_rest_pose_of_our_morph_glb(outputs):
    """Compatibility cell (glTF morph): the base primitive is imported, the morph targets (motion) are not."""
    imported = fourdgs.from_gltf(str(outputs["morph"]))
    g = imported.gaussians
    assert g.count == 12 and g.sh_degree == 1 and imported.metadata["coordinate_system"] == "y-up-right-handed"
    np.testing.assert_allclose(np.sort(g.positions, axis=0), np.sort(outputs["rub"].splats.means, axis=0), atol=1e-5)
