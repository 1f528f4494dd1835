"""Tests of uvmodel.uv.maps and texture_render: P, M_con vs loops, contact labels, texture and its render."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from uvmodel.hand import HandLayer, named_pose
from uvmodel.render import rasterize
from uvmodel.uv import UVMapper
from uvmodel.uv.maps import (
    TextureConfig,
    contact_from_map,
    contact_labels,
    contact_map,
    coordinate_map,
    mesh_from_coordinate_map,
    texture_map,
)
from uvmodel.uv.texture_render import render_textured, texture_loss_inputs

SIZE = (64, 64)


@pytest.fixture(scope="module")
def mapper(tmp_path_factory):
    return UVMapper("openhand-right", 64, cache_dir=tmp_path_factory.mktemp("uvcache"))


def _camera_hand(palm_to_camera=True, B=2):
    """Half-closed hands 0.45 m in front of a 64 x 64 camera, palm (or back) towards it."""
    layer = HandLayer("openhand-right", dtype=torch.float64)
    pose = torch.tensor(0.4 * named_pose("fist", layer.data)).expand(B, 16, 3).clone()
    pose[B - 1, 0] = torch.tensor([0.0, 0.3, 0.2], dtype=torch.float64)
    out = layer(pose)
    angle = np.pi / 2 if palm_to_camera else -np.pi / 2  # about x: -y (palm) -> -z or +z
    rot = torch.tensor([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    centre = out.verts.mean(1, keepdim=True)
    offset = torch.tensor([0.0, 0.0, 0.45], dtype=torch.float64)
    verts = (out.verts - centre) @ rot.T + offset
    joints = (out.joints - centre) @ rot.T + offset
    K = torch.tensor([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]], dtype=torch.float64).expand(B, 3, 3)
    return verts, joints, K.clone()


def test_coordinate_map_inverts(mapper):
    verts, joints, K = _camera_hand()
    root = joints[:, 0, 2]
    P = coordinate_map(mapper, verts, K, SIZE, root)
    assert P.shape == (2, 3, 64, 64) and torch.all(P[:, :, ~mapper.mask] == 0)
    assert P[:, :, mapper.mask].abs().max() <= 1.0  # u, v on the image, d within the scale
    back = mesh_from_coordinate_map(mapper, P, K, SIZE, root)
    assert ((back - verts).norm(dim=-1).mean() * 1000) < 1.0


def test_contact_map_matches_loop(mapper):
    g = torch.Generator().manual_seed(0)
    contact = torch.rand(2, mapper.n_verts, generator=g) < 0.6
    m_con = contact_map(mapper, contact)
    faces, face_index = mapper.faces.numpy(), mapper.atlas.face_index
    for b in range(2):
        ref = np.zeros((64, 64))
        for r in range(64):
            for c in range(64):
                f = face_index[r, c]
                ref[r, c] = float(f >= 0 and contact[b, faces[f]].all())
        np.testing.assert_array_equal(m_con[b].numpy(), ref)


def test_contact_round_trip_keeps_regions(mapper):
    verts, _, _ = _camera_hand()
    # A big region: the vertices within 4 cm of one vertex.
    tip = verts[:, mapper.faces[0, 0]][:, None]
    contact = (verts - tip).norm(dim=-1) < 0.04
    back = contact_from_map(mapper, contact_map(mapper, contact))
    inter, union = (back & contact).sum(), (back | contact).sum()
    assert inter / union > 0.8
    assert not (back & ~contact).any() or (back & ~contact).sum() < 0.05 * contact.sum()


def test_contact_labels_against_a_box():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    g = np.random.default_rng(0)
    points = g.uniform(-0.07, 0.07, size=(400, 3))
    outside = np.maximum(np.abs(points) - 0.05, 0)
    analytic = (np.linalg.norm(outside, axis=1) <= 0.004) | (np.abs(points) < 0.05).all(1)
    np.testing.assert_array_equal(contact_labels(points, box.vertices, box.faces), analytic)


def test_texture_map_samples_the_image_where_texels_project(mapper):
    verts, _, K = _camera_hand()
    cols = (torch.arange(64, dtype=torch.float64) / 64).expand(64, 64)
    image = torch.stack([cols, cols.T, torch.zeros(64, 64, dtype=torch.float64)]).expand(2, 3, 64, 64)
    tex = texture_map(mapper, image, verts, K)
    assert tex.visible.any(dim=(1, 2)).all() and not (tex.visible & ~mapper.mask).any()
    points = mapper.mesh_to_map(verts).permute(0, 2, 3, 1)
    px = points[..., :2] / points[..., 2:] * 100 + 32
    inner = tex.visible & (px > 1).all(-1) & (px < 63).all(-1)
    torch.testing.assert_close(tex.texture[:, 0][inner], ((px[..., 0] - 0.5) / 64)[inner], atol=1e-9, rtol=0)
    assert torch.all(tex.texture[:, :, ~mapper.mask] == 0)


def test_texture_visibility_back_faces_and_occluders(mapper):
    verts, _, K = _camera_hand()
    image = torch.ones(2, 3, 64, 64, dtype=torch.float64)
    palm = texture_map(mapper, image, verts, K).visible
    back = texture_map(mapper, image, _camera_hand(palm_to_camera=False)[0], K).visible
    assert (palm & back).sum() < 0.05 * palm.sum()  # palm texels and back texels hardly overlap
    wall = torch.tensor([[-1, -1, 0.3], [1, -1, 0.3], [1, 1, 0.3], [-1, 1, 0.3]], dtype=torch.float64)
    quad = torch.tensor([[0, 1, 2], [0, 2, 3]])
    hidden = texture_map(mapper, image, verts, K, occluders=(wall.expand(2, 4, 3), quad)).visible
    assert not hidden.any()
    behind = texture_map(mapper, image, verts, K, occluders=((wall + torch.tensor([0, 0, 0.5])).expand(2, 4, 3),
                                                              quad)).visible
    assert torch.equal(behind, palm)
    # Every visible texel projects onto a pixel whose visible triangle is its own or a close one.
    frags = rasterize(verts, mapper.faces, K, SIZE)
    points = mapper.mesh_to_map(verts).permute(0, 2, 3, 1)
    px = (points[..., :2] / points[..., 2:] * 100 + 32).floor().long().clamp(0, 63)
    b = torch.arange(2)[:, None, None].expand_as(px[..., 0])
    depth_gap = (frags.depth[b, px[..., 1], px[..., 0]] - points[..., 2]).abs()
    assert (depth_gap[palm] < TextureConfig().depth_tolerance_m).float().mean() > 0.95


def test_texture_render_round_trip(mapper):
    """Render a textured hand, read its texture map from the image, render again: same pixels."""
    verts, joints, K = _camera_hand()
    g = torch.Generator().manual_seed(0)
    skin = torch.nn.functional.avg_pool2d(torch.rand(2, 3, 64, 64, generator=g, dtype=torch.float64), 9,
                                          stride=1, padding=4, count_include_pad=False)
    image = render_textured(mapper, verts, skin, K, SIZE)
    tex = texture_map(mapper, image.image, verts, K)
    P = coordinate_map(mapper, verts, K, SIZE, joints[:, 0, 2])
    rendered, s_gt, target = texture_loss_inputs(mapper, P, tex.texture, image.image, verts, K, joints[:, 0, 2])
    both = rendered.mask & image.mask
    assert both.sum() > 0.97 * image.mask.sum()  # same silhouette as S_gt
    torch.testing.assert_close(s_gt[:, 0].bool(), image.mask)
    # Where every texel the lookup reads was visible, the second render reproduces the first.
    seen = render_textured(mapper, verts, tex.visible[:, None].expand(2, 3, 64, 64).double(), K, SIZE)
    clean = both & (seen.image[:, 0] > 1 - 1e-9)
    assert clean.sum() > 0.3 * image.mask.sum()
    err = (rendered.image - target).abs().amax(1)[clean]
    assert err.median() < 0.01 and err.quantile(0.9) < 0.05


def test_gradcheck(tmp_path):
    small = UVMapper("openhand-right", 16, cache_dir=tmp_path)
    verts, _, K = _camera_hand(B=1)
    size = (12, 12)
    K = K.clone()
    K[:, :2] *= 12 / 64
    g = torch.Generator().manual_seed(0)
    image = torch.rand(1, 3, 12, 12, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda im: texture_map(small, im, verts, K).texture, (image,), fast_mode=True)
    tex = torch.rand(1, 3, 16, 16, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: render_textured(small, verts, t, K, size).image, (tex,),
                                    fast_mode=True)


def test_bad_input(mapper):
    with pytest.raises(ValueError, match="contact: expected a bool"):
        contact_map(mapper, torch.zeros(1, mapper.n_verts))
    with pytest.raises(ValueError, match=r"contact: expected shape \(B, 1646\), got \(1, 5\)"):
        contact_map(mapper, torch.zeros(1, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"image: expected shape \(B, 3, H, W\), got \(3, 8, 8\)"):
        texture_map(mapper, torch.zeros(3, 8, 8), torch.zeros(1, mapper.n_verts, 3), torch.eye(3)[None])


def test_contact_terms_on_a_region_match_the_whole_hand():
    from graspeval.metrics.penetration import ObjectGeometry
    from uvmodel.uv.contact_speed import contact_terms, grow_region

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    g = np.random.default_rng(1)
    dirs = g.normal(size=(300, 3))
    points = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * g.uniform(0.04, 0.08, size=(300, 1))
    obj = ObjectGeometry(sphere.vertices, sphere.faces)
    full = contact_terms(points, obj)
    region = np.flatnonzero(np.linalg.norm(points, axis=1) < 0.056)  # holds every contact point
    part = contact_terms(points, obj, region)
    assert full.n_tested == 300 and part.n_tested == len(region) < 300
    assert part.penetration_m == pytest.approx(full.penetration_m, abs=1e-15) and full.penetration_m > 0
    # L_pene is the mean depth of the inside vertices, exact however deep (many are deeper than the 4 mm threshold)
    from graspeval.geometry.distance import surface_distance

    depth = surface_distance(points[full.inside], obj.surface).distance
    assert (depth > 0.004).mean() > 0.3 and full.penetration_m == pytest.approx(depth.mean(), abs=1e-15)
    np.testing.assert_array_equal(part.contact, full.contact)
    np.testing.assert_array_equal(part.inside, full.inside)
    faces = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6]])
    assert grow_region(faces, [0], 7).tolist() == [0, 1, 2]
    assert grow_region(faces, [0], 7, rings=2).tolist() == [0, 1, 2, 3, 4]


def test_maps_of_another_resolution_are_carried_through_the_mesh(tmp_path):
    """resample_maps gives the map of the same hand at the VAE's R: close to writing that hand at R directly,
    and much closer than an image resize (which blends texels across the atlas' seams)."""
    from uvmodel.uv.maps_file import resample_maps

    layer = HandLayer("openhand-right", dtype=torch.float64)
    verts = layer(torch.tensor(0.4 * named_pose("fist", layer.data))[None].expand(2, 16, 3).clone()).verts
    verts = (verts - verts.mean(1, keepdim=True)) / 0.1  # about the coordinate map's normalised range
    fine, coarse = (UVMapper("openhand-right", r, cache_dir=tmp_path) for r in (64, 32))
    prob = torch.sigmoid(verts[..., :1] * 3)  # a smooth per-vertex probability
    maps = {"sample_id": np.array(["a", "b"]), "uv": fine.mesh_to_map(verts).numpy().astype(np.float32),
            "contact_prob": fine.mesh_to_map(prob).numpy().astype(np.float16), "root_depth": np.ones(2),
            "image_size": np.asarray(64)}
    out = resample_maps(maps, coarse, "openhand-right")
    assert out["uv"].shape == (2, 3, 32, 32) and out["contact_prob"].shape == (2, 1, 32, 32)
    assert int(out["resampled_from"]) == 64 and out["sample_id"] is maps["sample_id"]
    inside = coarse.mask.numpy()
    direct = coarse.mesh_to_map(verts).numpy()
    err = np.abs(out["uv"] - direct)[:, :, inside]
    resized = torch.nn.functional.avg_pool2d(torch.as_tensor(maps["uv"]), 2).numpy()
    err_resize = np.abs(resized - direct)[:, :, inside]
    assert err.mean() < 0.01 and err.mean() < 0.3 * err_resize.mean(), (err.mean(), err_resize.mean())
    assert np.abs(out["contact_prob"] - coarse.mesh_to_map(prob).numpy())[:, :, inside].max() < 0.05
    assert not out["uv"][:, :, ~inside].any()  # outside the atlas stays 0, as every map
    assert resample_maps(maps, fine, "openhand-right") is maps
