"""The glTF writer's fused frame change equals ``convert_frame`` bit for bit (reference vs fast)."""

from __future__ import annotations

import itertools
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import animus3d_io
from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats
from animus3d_io.formats.gltf.builder import color_fallback
from animus3d_io.formats.gltf.sh_stream import ShColorStream
from animus3d_io.transforms import convert_frame, rotate_sh, transform_quats, transform_quats_xyzw
from animus3d_io.transforms.signed import SignedPermutation

# RDF: COLMAP (180° about x, SH signs only); RFU: Z-up (90° about x, dense SH bands);
# RUF, LUB: mirrors (det −1); DRB, BDL: other proper axis changes
SOURCES = ["RDF", "RFU", "RUF", "LUB", "DRB", "BDL"]
N = 2 * 4096 + 37  # crosses the streaming chunk boundaries, with a partial last chunk


def _asset(seed: int, frame: str, degree: int, frames: int) -> SplatAsset:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(N, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    means = rng.normal(size=(N, 3)).astype(np.float32)
    means[::7, 1] = -0.0  # signed zeros must survive every path alike
    sh = (rng.normal(size=(N, (degree + 1) ** 2, 3)) * 0.5).astype(np.float32)
    sh.reshape(-1)[::11] = 0.0
    splats = Splats(
        means=means,
        quats=q,
        scales=rng.uniform(0.001, 0.2, (N, 3)).astype(np.float32),
        opacities=rng.uniform(0, 1, N).astype(np.float32),
        sh=sh,
    )
    motion = None
    if frames:
        motion = BakedMotion(
            times=np.arange(frames) / 24.0, offsets=(rng.normal(size=(frames, N, 3)) * 0.01).astype(np.float32)
        )
    return SplatAsset(splats, motion, Metadata(name="fused", fps=24.0 if frames else None, frame=frame))


def _glb_parts(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    json_len = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + json_len])
    doc["extensions"]["ANIMUS3D_splat_asset"].pop("sourceFrame")
    return doc, data[20 + json_len :]


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    frame=st.sampled_from(SOURCES),
    degree=st.sampled_from([1, 3]),
    frames=st.sampled_from([0, 2]),
)
def test_fused_write_equals_writing_the_converted_asset(tmp_path_factory, seed, frame, degree, frames) -> None:
    tmp = tmp_path_factory.mktemp("fused")
    asset = _asset(seed, frame, degree, frames)
    animus3d_io.save(asset, tmp / "fused.glb", validate=False)
    animus3d_io.save(convert_frame(asset, "RUB"), tmp / "reference.glb", validate=False)
    fused_doc, fused_bin = _glb_parts(tmp / "fused.glb")
    ref_doc, ref_bin = _glb_parts(tmp / "reference.glb")
    assert fused_bin == ref_bin
    assert fused_doc == ref_doc


def _signed_permutation_matrices() -> list[np.ndarray]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            out.append(m)
    return out


@pytest.mark.parametrize("m", _signed_permutation_matrices())
def test_quats_straight_to_xyzw_equal_transform_then_reorder(m: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(1000, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[::5, 2] = -0.0
    expected = transform_quats(q, m)[:, [1, 2, 3, 0]]
    assert transform_quats_xyzw(q, m).tobytes() == np.ascontiguousarray(expected).tobytes()


def test_quats_xyzw_general_rotation() -> None:
    rng = np.random.default_rng(4)
    q = rng.normal(size=(100, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    expected = np.ascontiguousarray(transform_quats(q, r)[:, [1, 2, 3, 0]])
    assert transform_quats_xyzw(q, r).tobytes() == expected.tobytes()


@pytest.mark.parametrize("group", [1, 3])
@pytest.mark.parametrize("rows", [0, 1, 63, 64, 65, 1000])
def test_signed_permutation_kernel_matches_reference(group: int, rows: int) -> None:
    rng = np.random.default_rng(rows + group)
    c = 16 if group == 3 else 4
    perm = rng.permutation(c)
    signs = rng.choice([-1.0, 1.0], c)
    values = rng.normal(size=(rows, c, group)).astype(np.float32)
    values.reshape(-1)[::3] = -0.0
    expected = np.multiply(values[:, perm, :], signs.astype(np.float32)[None, :, None])
    kernel = SignedPermutation(perm, signs, group=group)
    whole = kernel(values)
    assert whole.tobytes() == expected.tobytes()
    into = np.empty_like(values)
    for i in range(0, rows, 17):  # chunk by chunk into a buffer: the same bits
        kernel(values[i : i + 17], out=into[i : i + 17])
    assert into.tobytes() == expected.tobytes()


@pytest.mark.parametrize("frame", SOURCES)
def test_sh_stream_equals_rotate_sh_and_color_fallback(frame: str) -> None:
    asset = _asset(7, frame, 3, 0)
    s = asset.splats
    m = asset.metadata.frame.matrix_to("RUB")
    stream = ShColorStream(s.sh, s.opacities, "srgb_rec709_display", m, with_color=True)
    colors_first = b"".join(c.tobytes() for c in stream.color_chunks())  # before the SH pass: computed
    streamed = b"".join(np.ascontiguousarray(c).tobytes() for c in stream.sh_chunks())
    colors_after = b"".join(c.tobytes() for c in stream.color_chunks())  # filled in by the SH pass
    assert streamed == rotate_sh(s.sh, m).tobytes()
    expected = color_fallback(np.ascontiguousarray(s.sh[:, 0, :]), s.opacities, "srgb_rec709_display").tobytes()
    assert colors_first == expected
    assert colors_after == expected
