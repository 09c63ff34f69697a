"""``animus3d_io.from_mesh`` and ``animus3d convert --from-mesh``: meshes trimesh builds here, sampled into splats.

The checks use readers and geometry routines other than ours: trimesh's own closest-point and barycentric
routines (``trimesh.triangles``), Pillow's ``getpixel``, scipy's ``map_coordinates`` and ``cKDTree``, and
plyfile for the CLI's PLY.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

trimesh = pytest.importorskip("trimesh")
Image = pytest.importorskip("PIL.Image")
plyfile = pytest.importorskip("plyfile")

import animus3d_io  # noqa: E402
from animus3d_io import FormatError, MissingDependencyError, OptionError, from_mesh  # noqa: E402
from animus3d_io.activations import SH_C0  # noqa: E402
from animus3d_io.cli.main import main  # noqa: E402
from animus3d_io.mesh.sampling import sample_faces, stratified_counts  # noqa: E402
from animus3d_io.mesh.texture import bilinear  # noqa: E402
from animus3d_io.quaternions import quat_to_matrix  # noqa: E402
from animus3d_io.transforms import convert_frame  # noqa: E402

# ---------------------------------------------------------------- meshes built here

CELL = 16  # texels per atlas cell side
CELL_COLOURS = [(220, 60, 50), (60, 170, 80), (50, 90, 200), (240, 200, 40), (160, 70, 190), (40, 190, 200)]
SIDES = [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]  # (axis, sign) of each box side, in atlas order


def atlas(cell: int = CELL) -> Image.Image:
    """3 × 2 cells of ``cell`` texels, each one flat colour of CELL_COLOURS (row-major from the top left)."""
    img = np.zeros((2 * cell, 3 * cell, 3), np.uint8)
    for k, colour in enumerate(CELL_COLOURS):
        r, c = divmod(k, 3)
        img[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell] = colour
    return Image.fromarray(img)


def textured_box(image: Image.Image | None = None, diffuse=(255, 255, 255, 255), inset: float = 2.0):
    """A unit cube centred at the origin (24 vertices), side k's quad mapped into atlas cell k, ``inset``
    texels inside the cell's border so that bilinear filtering never reaches a neighbouring cell."""
    image = atlas() if image is None else image
    w, h = image.size
    verts, uvs, faces = [], [], []
    for k, (axis, sign) in enumerate(SIDES):
        u_axis, v_axis = [a for a in range(3) if a != axis]
        r, c = divmod(k, 3)
        u0, u1 = (c * CELL + inset) / w, ((c + 1) * CELL - inset) / w
        v_top, v_bottom = 1 - (r * CELL + inset) / h, 1 - ((r + 1) * CELL - inset) / h
        for du, dv in [(0, 0), (1, 0), (1, 1), (0, 1)]:
            p = np.zeros(3)
            p[axis] = 0.5 * sign
            p[u_axis] = du - 0.5
            p[v_axis] = dv - 0.5
            verts.append(p)
            uvs.append([u0 + du * (u1 - u0), v_bottom + dv * (v_top - v_bottom)])
        b = 4 * k
        faces += [[b, b + 1, b + 2], [b, b + 2, b + 3]]
    mesh = trimesh.Trimesh(np.array(verts), np.array(faces), process=False)
    material = trimesh.visual.material.SimpleMaterial(image=image, diffuse=diffuse)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.array(uvs), material=material)
    return mesh


def box_side(points: np.ndarray) -> np.ndarray:
    """``[n]`` index into SIDES of the side each point of the unit cube lies on."""
    axis = np.argmax(np.abs(points), axis=1)
    sign = np.sign(points[np.arange(len(points)), axis]).astype(int)
    lookup = {s: k for k, s in enumerate(SIDES)}
    return np.array([lookup[(int(a), int(s))] for a, s in zip(axis, sign)])


def vertex_coloured_sphere(subdivisions: int = 2):
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    rgb = np.round((sphere.vertices + 1.0) / 2.0 * 255.0).astype(np.uint8)
    sphere.visual.vertex_colors = np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)
    return sphere


def nearest_faces(mesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brute force with trimesh's own routine: ``(face [n], distance [n], closest point [n, 3])``."""
    tri = mesh.triangles
    n, f = len(points), len(tri)
    closest = trimesh.triangles.closest_point(np.repeat(tri[None], n, 0).reshape(-1, 3, 3), np.repeat(points, f, 0))
    dist = np.linalg.norm(closest - np.repeat(points, f, 0), axis=1).reshape(n, f)
    face = np.argmin(dist, axis=1)
    return face, dist[np.arange(n), face], closest.reshape(n, f, 3)[np.arange(n), face]


def thin_axes(asset) -> np.ndarray:
    """``[n, 3]`` the rotation's axis along which each splat has its smallest scale."""
    rot = quat_to_matrix(asset.splats.quats)
    k = np.argmin(asset.splats.scales, axis=1)
    return rot[np.arange(len(k)), :, k]


def expected_share(mesh, n: int) -> np.ndarray:
    return n * mesh.area_faces / mesh.area_faces.sum()


# ---------------------------------------------------------------- coverage


def test_stratified_counts_are_floor_or_ceil_of_each_face_share_and_sum_to_n():
    rng = np.random.default_rng(1)
    areas = np.concatenate([rng.random(200) ** 4, np.zeros(7)])  # very uneven, with degenerate faces
    rng.shuffle(areas)
    for n in (1, 13, 1000, 12345):
        counts = stratified_counts(areas, n, np.random.default_rng(n))
        share = n * areas / areas.sum()
        assert counts.sum() == n
        assert np.all(counts >= np.floor(share - 1e-9)) and np.all(counts <= np.ceil(share + 1e-9))
        assert np.all(counts[areas == 0] == 0)


def test_stratified_counts_average_the_share_over_seeds():
    areas = np.array([0.1, 0.25, 0.05, 0.6])
    mean = np.mean([stratified_counts(areas, 3, np.random.default_rng(s)) for s in range(4000)], axis=0)
    np.testing.assert_allclose(mean, 3 * areas / areas.sum(), atol=0.03)  # unbiased, not rounded


def test_points_are_uniform_inside_a_face():
    """scipy's tests: the four midpoint sub-triangles (equal areas) get equal counts (chi-square), and the
    first barycentric coordinate has the uniform-triangle law P(b0 <= x) = 1 - (1 - x)^2 (Kolmogorov-Smirnov)."""
    stats = pytest.importorskip("scipy.stats")
    _, bary = sample_faces(np.array([20000]), np.random.default_rng(8))
    corner = np.argmax(bary > 0.5, axis=1)  # b_k > 1/2: the sub-triangle at corner k; none: the middle one
    middle = ~np.any(bary > 0.5, axis=1)
    counts = [np.sum((corner == k) & ~middle) for k in range(3)] + [np.sum(middle)]
    assert stats.chisquare(counts).pvalue > 1e-3, counts
    assert stats.kstest(bary[:, 0], lambda x: 1 - (1 - np.clip(x, 0, 1)) ** 2).pvalue > 1e-3


def test_every_face_of_the_sphere_gets_its_area_share():
    sphere = vertex_coloured_sphere(subdivisions=1)  # 80 faces
    n = 2000
    asset = from_mesh(sphere, n_splats=n, seed=7)
    face, _, _ = nearest_faces(sphere, asset.splats.means.astype(np.float64))
    counts = np.bincount(face, minlength=len(sphere.faces))
    share = expected_share(sphere, n)
    assert counts.sum() == n
    assert np.all(np.abs(counts - share) < 1.0 + 1e-6), np.max(np.abs(counts - share))


def test_every_side_of_the_box_gets_its_area_share():
    n = 601  # not a multiple of 6: sides get 100 or 101
    asset = from_mesh(textured_box(), n_splats=n, seed=3)
    counts = np.bincount(box_side(asset.splats.means.astype(np.float64)), minlength=6)
    assert counts.sum() == n and set(counts) <= {100, 101}, counts


# ---------------------------------------------------------------- on the surface, flat on the face


@pytest.mark.parametrize("make", [textured_box, vertex_coloured_sphere], ids=["box", "sphere"])
def test_samples_lie_on_the_surface_with_the_thin_axis_along_the_face_normal(make):
    mesh = make()
    asset = from_mesh(mesh, n_splats=500, seed=11)
    points = asset.splats.means.astype(np.float64)
    face, dist, _ = nearest_faces(mesh, points)
    assert dist.max() < 1e-6
    dots = np.abs(np.einsum("nk,nk->n", thin_axes(asset), mesh.face_normals[face]))
    assert dots.min() > 1 - 1e-6
    np.testing.assert_allclose(np.linalg.norm(asset.splats.quats, axis=1), 1.0, atol=1e-6)
    rot = quat_to_matrix(asset.splats.quats)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-6)


def test_sizes_follow_the_sample_spacing_and_the_thickness_ratio():
    box = textured_box()
    asset = from_mesh(box, n_splats=600, size_factor=0.5, thickness_ratio=0.02)
    spacing = np.sqrt(6.0 / 600)
    np.testing.assert_allclose(asset.splats.scales[:, :2], 0.5 * spacing, rtol=1e-6)
    np.testing.assert_allclose(asset.splats.scales[:, 2], 0.02 * 0.5 * spacing, rtol=1e-6)


def test_default_size_covers_a_flat_square_at_the_default_opacity():
    """The claim in docs/mesh.md and config.DEFAULT_SIZE_FACTOR: mean accumulated α ≥ 0.95 face-on."""
    spatial = pytest.importorskip("scipy.spatial")
    square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    splats = from_mesh(square, n_splats=4000).splats
    grid = np.stack(np.meshgrid(np.linspace(0.2, 0.8, 60), np.linspace(0.2, 0.8, 60)), -1).reshape(-1, 2)
    dist, _ = spatial.cKDTree(splats.means[:, :2]).query(grid, k=96)
    alpha = 1 - np.prod(1 - splats.opacities[0] * np.exp(-0.5 * (dist / splats.scales[0, 0]) ** 2), axis=1)
    assert alpha.mean() > 0.95 and np.mean(alpha < 0.5) < 0.01


# ---------------------------------------------------------------- colour


def test_each_box_side_takes_its_atlas_cell_colour():
    asset = from_mesh(textured_box(), n_splats=900, seed=5)
    side = box_side(asset.splats.means.astype(np.float64))
    expected = np.array(CELL_COLOURS, np.float64)[side] / 255.0
    np.testing.assert_allclose(asset.splats.colors, expected, atol=2e-6)
    np.testing.assert_allclose(asset.splats.sh[:, 0], (expected - 0.5) / SH_C0, atol=1e-5)
    assert asset.metadata.provenance["colour_sources"] == {"texture": 900}
    assert asset.metadata.color_space == "srgb_rec709_display"


def test_sample_colour_is_the_texel_at_its_uv_read_by_pillow():
    """A unit square with uv = (x, y) and a texture of 4 × 4-texel blocks, each its own random colour: a
    sample whose UV is more than one texel from every block edge has exactly that block's colour, which
    Pillow reads at pixel (u·W, (1 − v)·H) (image row 0 is v = 1)."""
    rng = np.random.default_rng(2)
    blocks = rng.integers(0, 256, size=(8, 8, 3), dtype=np.uint8)
    image = Image.fromarray(np.repeat(np.repeat(blocks, 4, axis=0), 4, axis=1))  # 32 × 32
    square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    square.visual = trimesh.visual.TextureVisuals(uv=square.vertices[:, :2].copy(), image=image)
    asset = from_mesh(square, n_splats=3000, seed=9)
    uv = asset.splats.means[:, :2].astype(np.float64)
    texel = uv * 32.0
    texel[:, 1] = (1.0 - uv[:, 1]) * 32.0
    inside = np.all(np.abs(texel / 4.0 - np.round(texel / 4.0)) * 4.0 > 1.0, axis=1)
    assert inside.sum() > 200
    expected = np.array([image.getpixel((int(x), int(y))) for x, y in texel[inside]], np.float64) / 255.0
    np.testing.assert_allclose(asset.splats.colors[inside], expected, atol=2e-6)


def test_bilinear_matches_scipy_map_coordinates_with_wrap():
    ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(4)
    image = rng.random((7, 11, 4))
    uv = rng.uniform(-1.5, 2.5, size=(500, 2))
    rows = (1.0 - uv[:, 1]) * 7 - 0.5
    cols = uv[:, 0] * 11 - 0.5
    for c in range(4):
        ref = ndimage.map_coordinates(image[..., c], [rows, cols], order=1, mode="grid-wrap")
        np.testing.assert_allclose(bilinear(image, uv)[:, c], ref, atol=1e-12)


def test_vertex_colours_are_interpolated_barycentrically():
    sphere = vertex_coloured_sphere()
    asset = from_mesh(sphere, n_splats=400, seed=1)
    points = asset.splats.means.astype(np.float64)
    face, _, closest = nearest_faces(sphere, points)
    bary = trimesh.triangles.points_to_barycentric(sphere.triangles[face], closest)
    corners = sphere.visual.vertex_colors[sphere.faces[face], :3].astype(np.float64) / 255.0
    expected = np.einsum("nk,nkc->nc", bary, corners)
    np.testing.assert_allclose(asset.splats.colors, expected, atol=2e-5)
    assert asset.metadata.provenance["colour_sources"] == {"vertex": 400}


def test_face_colours_material_colour_and_the_grey_default():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    palette = np.random.default_rng(0).integers(0, 256, size=(len(sphere.faces), 3), dtype=np.uint8)
    sphere.visual.face_colors = np.concatenate([palette, np.full((len(palette), 1), 255, np.uint8)], axis=1)
    asset = from_mesh(sphere, n_splats=300)
    face, _, _ = nearest_faces(sphere, asset.splats.means.astype(np.float64))
    np.testing.assert_allclose(asset.splats.colors, palette[face] / 255.0, atol=2e-6)

    plain = trimesh.creation.box()
    grey = from_mesh(plain, n_splats=50)
    np.testing.assert_array_equal(grey.splats.sh, 0.0)  # colour 0.5
    assert grey.metadata.provenance["colour_sources"] == {"default": 50}

    lit = trimesh.creation.box()
    lit.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(baseColorFactor=[0.5, 0.25, 1.0, 1.0])
    )
    factor = np.asarray(lit.visual.material.baseColorFactor[:3], np.float64) / 255.0  # trimesh keeps 8 bits
    srgb = np.where(factor <= 0.0031308, 12.92 * factor, 1.055 * factor ** (1 / 2.4) - 0.055)  # IEC 61966-2-1
    np.testing.assert_allclose(from_mesh(lit, n_splats=20).splats.colors, np.tile(srgb, (20, 1)), atol=2e-6)


def test_a_gltf_base_colour_factor_multiplies_the_texture_in_linear_light(tmp_path):
    """trimesh gives a SimpleMaterial the diffuse 102/255 unless told, and writes it to GLB as baseColorFactor;
    glTF says that factor (linear) multiplies the sRGB-decoded texture."""
    path = tmp_path / "dim.glb"
    textured_box(diffuse=None).export(path)
    asset = from_mesh(path, n_splats=120, seed=0)
    side = box_side(asset.splats.means.astype(np.float64))
    texel = np.array(CELL_COLOURS, np.float64)[side] / 255.0
    linear = np.where(texel <= 0.04045, texel / 12.92, ((texel + 0.055) / 1.055) ** 2.4) * (102 / 255)
    expected = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(asset.splats.colors, expected, atol=2e-6)


def test_alpha_below_one_is_reported_not_used():
    sphere = vertex_coloured_sphere(subdivisions=1)
    sphere.visual.vertex_colors[:, 3] = 128
    with pytest.warns(UserWarning, match=r"alpha is below 1 at 40 of 40 samples; it is not used: .*opacity 0.5"):
        asset = from_mesh(sphere, n_splats=40, opacity=0.5)
    np.testing.assert_array_equal(asset.splats.opacities, np.float32(0.5))


# ---------------------------------------------------------------- files, scenes, frames, provenance


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_round_trip_through_a_file_trimesh_writes(tmp_path, suffix):
    box = textured_box()
    path = tmp_path / f"box{suffix}"
    box.export(path)
    from_file = from_mesh(path, n_splats=700, seed=4)
    side = box_side(from_file.splats.means.astype(np.float64))
    np.testing.assert_allclose(from_file.splats.colors, np.array(CELL_COLOURS)[side] / 255.0, atol=2e-6)
    counts = np.bincount(side, minlength=6)
    assert counts.sum() == 700 and set(counts) <= {116, 117}
    in_memory = from_mesh(box, n_splats=700, seed=4)
    np.testing.assert_allclose(from_file.splats.means, in_memory.splats.means, atol=1e-6)  # same faces, same order
    np.testing.assert_allclose(from_file.splats.sh, in_memory.splats.sh, atol=1e-5)
    prov = from_file.metadata.provenance
    assert prov["source"] == path.name and len(prov["source_blake3"]) == 64 and str(tmp_path) not in str(prov)
    assert prov["format"] == "mesh" and prov["mesh_format"] == suffix[1:]
    assert prov["sampling"]["n_splats"] == 700 and prov["sampling"]["seed"] == 4
    assert from_file.metadata.frame.code == "RUB"
    assert prov["frame_assumed"] is (suffix != ".glb")  # glTF fixes +Y up; OBJ records nothing
    assert from_file.metadata.name == "box"


def test_a_scene_is_flattened_with_its_node_transforms(tmp_path):
    scene = trimesh.Scene()
    small = trimesh.creation.box(extents=(1, 1, 1))
    big = trimesh.creation.box(extents=(2, 2, 2))
    moved = trimesh.transformations.rotation_matrix(0.7, [0, 1, 1]) @ trimesh.transformations.translation_matrix(
        [5, 0, 0]
    )
    scene.add_geometry(small, geom_name="small", node_name="a")
    scene.add_geometry(big, geom_name="big", node_name="b", transform=moved)
    path = tmp_path / "scene.glb"
    scene.export(path)
    for source in (scene, path):
        asset = from_mesh(source, n_splats=1000, seed=2)
        world = [small, big.copy().apply_transform(moved)]
        dists = np.stack([nearest_faces(m, asset.splats.means.astype(np.float64))[1] for m in world], axis=1)
        assert dists.min(axis=1).max() < 1e-5  # every splat on one of the placed boxes
        on_big = int(np.sum(dists[:, 1] < dists[:, 0]))
        assert on_big in (800, 801, 799)  # areas 24 : 6 (floor/ceil per face, summed over 12 faces)
        assert sorted(asset.metadata.provenance["geometries"]) == ["big", "small"]


def test_assume_frame_labels_the_mesh(tmp_path):
    path = tmp_path / "part.stl"
    trimesh.creation.box().export(path)
    asset = from_mesh(path, n_splats=30, assume_frame="RFU")
    assert asset.metadata.frame.code == "RFU" and asset.metadata.provenance["frame_assumed"] is False
    assert asset.metadata.provenance["sampling"]["assume_frame"] == "RFU"
    yup = convert_frame(asset, "RUB")
    np.testing.assert_allclose(yup.splats.means[:, 1], asset.splats.means[:, 2], atol=1e-6)  # Z up became Y up


# ---------------------------------------------------------------- reproducibility (hypothesis)

TETRA = trimesh.Trimesh(
    [[0, 0, 0], [1.0, 0, 0], [0.2, 0.9, 0], [0.3, 0.3, 0.8], [3, 3, 3], [3.01, 3, 3], [3, 3.01, 3]],
    [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3], [4, 5, 6]],  # a tetrahedron and a tiny, far triangle
    process=False,
)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 400), seed=st.integers(0, 2**32 - 1))
def test_any_count_and_seed_give_exactly_n_on_surface_samples_reproducibly(n, seed):
    a = from_mesh(TETRA, n_splats=n, seed=seed)
    b = from_mesh(TETRA, n_splats=n, seed=seed)
    assert a.count == n
    assert a.splats.allclose(b.splats, rtol=0, atol=0)
    face, dist, _ = nearest_faces(TETRA, a.splats.means.astype(np.float64))
    assert dist.max() < 1e-5
    counts = np.bincount(face, minlength=5)
    share = expected_share(TETRA, n)
    assert np.all(np.abs(counts - share) < 1.0 + 1e-6)
    assert np.all(np.abs(np.einsum("nk,nk->n", thin_axes(a), TETRA.face_normals[face])) > 1 - 1e-5)
    assert animus3d_io.validate(a) == []


def test_different_seeds_place_samples_differently():
    a = from_mesh(TETRA, n_splats=50, seed=1)
    b = from_mesh(TETRA, n_splats=50, seed=2)
    assert not np.allclose(a.splats.means, b.splats.means)


# ---------------------------------------------------------------- the command line


def test_cli_from_mesh_writes_a_ply_that_we_and_plyfile_read(tmp_path, capsys):
    src = tmp_path / "box.glb"
    textured_box().export(src)
    out = tmp_path / "box.ply"
    code = main(["--quiet", "convert", str(src), str(out), "--from-mesh", "--splats", "500", "--opacity", "0.7"])
    assert code == 0, capsys.readouterr().err
    assert "500 splats" in capsys.readouterr().out
    ours = animus3d_io.load(out)
    assert ours.count == 500
    np.testing.assert_allclose(ours.splats.opacities, 0.7, atol=1e-6)
    vertex = plyfile.PlyData.read(str(out))["vertex"]
    assert vertex.count == 500
    np.testing.assert_allclose(vertex["opacity"], np.log(0.7 / 0.3), atol=1e-5)  # logit α in the file
    expected = from_mesh(src, n_splats=500, opacity=0.7)
    colour = 0.5 + SH_C0 * np.stack([vertex[f"f_dc_{c}"] for c in range(3)], axis=1)
    np.testing.assert_allclose(np.sort(colour, axis=0), np.sort(expected.splats.colors, axis=0), atol=1e-5)


@pytest.mark.parametrize(
    ("argv", "code", "message"),
    [
        (["--splats", "10"], 2, r"--splats only apply with --from-mesh"),
        (["--from-mesh", "--input-format", "ply"], 2, r"--from-mesh and --input-format 'ply' both say"),
        (["--from-mesh", "--splats", "0"], 1, r"box\.glb: value 0: mesh option n_splats: must be an integer >= 1"),
        (["--from-mesh", "--opacity", "1.5"], 1, r"value 1\.5: mesh option opacity: must be a number in \(0, 1\]"),
    ],
)
def test_cli_from_mesh_usage_and_value_errors(tmp_path, capsys, argv, code, message):
    src = tmp_path / "box.glb"
    textured_box().export(src)
    assert main(["--quiet", "convert", str(src), str(tmp_path / "o.ply"), *argv]) == code
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "o.ply").exists()


def test_cli_from_mesh_missing_file(tmp_path, capsys):
    assert main(["--quiet", "convert", str(tmp_path / "nope.obj"), str(tmp_path / "o.ply"), "--from-mesh"]) == 1
    assert "nope.obj: no such file" in capsys.readouterr().err


# ---------------------------------------------------------------- malformed inputs


def _pointcloud_file(tmp_path: Path) -> Path:
    path = tmp_path / "points.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(path)
    return path


def _garbage(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.write_bytes(b"this is not a mesh at all")
    return path


def _texture_without_uv(_: Path):
    box = trimesh.creation.box()
    box.visual = trimesh.visual.TextureVisuals(uv=None, image=atlas())
    return box


def _uv_count_mismatch(_: Path):
    box = trimesh.creation.box()
    box.visual = trimesh.visual.TextureVisuals(uv=np.zeros((3, 2)), image=atlas())
    return box


def _nan_vertex(_: Path):
    box = trimesh.creation.box()
    vertices = box.vertices.copy()
    vertices[3] = [np.nan, 0.0, 0.0]
    return trimesh.Trimesh(vertices, box.faces, process=False)


def _sixteen_bit_texture(_: Path):
    return textured_box(image=Image.fromarray(np.zeros((32, 48), np.uint16)))


MALFORMED = [
    ("empty mesh", lambda p: trimesh.Trimesh(), FormatError, r"the mesh has no faces"),
    (
        "zero area",
        lambda p: trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2], [0, 2, 1]], process=False),
        FormatError,
        r"property 'faces': value 0\.0: the mesh's surface area is 0\.0 over 2 faces: every face is degenerate",
    ),
    (
        "point cloud object",
        lambda p: trimesh.PointCloud(np.zeros((5, 3))),
        FormatError,
        r"only PointCloud geometry \(a point cloud or lines, not a surface\): from_mesh needs a triangle mesh",
    ),
    ("point cloud file", _pointcloud_file, FormatError, r"points\.ply: only PointCloud geometry"),
    (
        "texture without UVs",
        _texture_without_uv,
        FormatError,
        r"element 'mesh': property 'visual\.uv': value None: the mesh has a texture but no UV coordinates",
    ),
    (
        "UV count",
        _uv_count_mismatch,
        FormatError,
        r"property 'visual\.uv': UV array has shape \(3, 2\), expected \(8, 2\)",
    ),
    (
        "NaN vertex",
        _nan_vertex,
        FormatError,
        r"row 3: property 'vertices': value \[nan, 0\.0, 0\.0\]: vertex position is not finite",
    ),
    (
        "face index out of range",
        lambda p: trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 5]], process=False),
        FormatError,
        r"row 0: property 'faces': value \[0, 1, 5\]: face refers to a vertex outside 0\.\.2",
    ),
    (
        "16-bit texture",
        _sixteen_bit_texture,
        FormatError,
        r"property 'visual\.material\.image': value 'I;16': texture image mode is not 8 bits per channel",
    ),
    ("garbage GLB", lambda p: _garbage(p, "bad.glb"), FormatError, r"bad\.glb: trimesh cannot read it as glb"),
    ("garbage OBJ", lambda p: _garbage(p, "bad.obj"), FormatError, r"bad\.obj: no geometry: from_mesh needs"),
    ("unknown suffix", lambda p: _garbage(p, "bad.xyzw"), FormatError, r"bad\.xyzw: trimesh reads no '\.xyzw' files"),
    ("missing file", lambda p: p / "absent.glb", FileNotFoundError, r"absent\.glb: no such file"),
    ("not a mesh", lambda p: {"vertices": []}, TypeError, r"expected a path, a trimesh\.Trimesh or a trimesh\.Scene"),
]


@pytest.mark.parametrize(("case", "make", "error", "message"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_inputs(tmp_path, case, make, error, message):
    with pytest.raises(error, match=message):
        from_mesh(make(tmp_path), n_splats=10)


BAD_SETTINGS = [
    ({"n_splats": 0}, r"value 0: mesh option n_splats: must be an integer >= 1"),
    ({"n_splats": -3}, r"value -3: mesh option n_splats: must be an integer >= 1"),
    ({"n_splats": 2.5}, r"value 2\.5: mesh option n_splats: expected an integer"),
    ({"n_splats": True}, r"value True: mesh option n_splats: expected an integer"),
    ({"opacity": 0.0}, r"value 0\.0: mesh option opacity: must be a number in \(0, 1\]"),
    ({"opacity": float("nan")}, r"value nan: mesh option opacity"),
    ({"seed": -1}, r"value -1: mesh option seed: must be an integer >= 0"),
    ({"size_factor": -1.0}, r"value -1\.0: mesh option size_factor: must be a finite number > 0"),
    ({"thickness_ratio": 0.0}, r"value 0\.0: mesh option thickness_ratio: must be a number in \(0, 1\]"),
    ({"assume_frame": "XYZ"}, r"value 'XYZ': mesh option assume_frame"),
]


@pytest.mark.parametrize(("settings_", "message"), BAD_SETTINGS, ids=[str(s[0]) for s in BAD_SETTINGS])
def test_bad_settings_name_the_setting_and_the_value(tmp_path, settings_, message):
    path = tmp_path / "box.obj"
    with pytest.raises(OptionError, match=r"box\.obj: " + message):
        from_mesh(path, **{"n_splats": 10, **settings_})  # checked before the file is opened: it need not exist


def test_missing_trimesh_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "trimesh", None)  # import trimesh now raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'animus3d\[mesh\]'"):
        from_mesh("anything.glb", n_splats=5)


def test_animus3d_io_and_its_cli_import_without_trimesh():
    code = (
        "import sys; sys.modules['trimesh'] = None; sys.modules['PIL'] = None\n"
        "import animus3d_io, animus3d_io.cli.convert\n"
        "assert callable(animus3d_io.from_mesh)\n"
        "try:\n    animus3d_io.from_mesh('x.glb', n_splats=3)\n"
        "except animus3d_io.MissingDependencyError as e:\n    print(e)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "pip install 'animus3d[mesh]'" in res.stdout
