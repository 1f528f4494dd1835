"""Tests of uvmodel.uv.mapper and .stencil: rasterisation vs a per-texel loop, bilinear sampling vs
grid_sample, the surface-fit stencil vs a slow least-squares reference, noise gain, round trip."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch
import torch.nn.functional as nnf

from graspeval.assets.hands import load_hand_model
from uvmodel.hand import HandLayer
from uvmodel.uv import UVMapper, build_atlas

mapper_mod = importlib.import_module("uvmodel.uv.mapper")
stencil_mod = importlib.import_module("uvmodel.uv.stencil")


@pytest.fixture(scope="module")
def model():
    return load_hand_model("openhand-right")


@pytest.fixture(scope="module")
def mapper64(tmp_path_factory):
    return UVMapper("openhand-right", 64, cache_dir=tmp_path_factory.mktemp("uvcache"))


@pytest.fixture(scope="module")
def posed():
    layer = HandLayer("openhand-right", dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    return layer((torch.rand(4, 16, 3, generator=g, dtype=torch.float64) - 0.5) * 0.8).verts


def _reference_atlas(vt, ft, res):
    """Per texel centre, the first UV triangle containing it (edges included) and its barycentrics."""
    face_index, bary = -np.ones((res, res), np.int64), np.zeros((res, res, 3))
    tri = vt[ft]  # (F, 3, 2)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    for r in range(res):
        for col in range(res):
            p = np.array([(col + 0.5) / res, 1 - (r + 0.5) / res])
            l1 = ((p[0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (p[1] - a[:, 1]) * (c[:, 0] - a[:, 0])) / det
            l2 = ((b[:, 0] - a[:, 0]) * (p[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[0] - a[:, 0])) / det
            lam = np.stack([1 - l1 - l2, l1, l2], 1)
            hit = np.flatnonzero((lam >= -1e-9).all(1) & (np.abs(det) > 1e-15))
            if len(hit):
                face_index[r, col], bary[r, col] = hit[0], lam[hit[0]]
    return face_index, bary


def test_uv_rasterisation_matches_loop(model):
    res = 24
    atlas = build_atlas(model.vt, model.ft, model.faces, res)
    ref_face, ref_bary = _reference_atlas(model.vt, model.ft.astype(np.int64), res)
    # Texel centres exactly on a shared edge may go to either triangle: compare the interpolated UV.
    assert np.array_equal(atlas.face_index >= 0, ref_face >= 0)
    inside = ref_face >= 0
    uv = lambda f, w: (model.vt[model.ft[f[inside]]] * w[inside][..., None]).sum(1)  # noqa: E731
    np.testing.assert_allclose(uv(atlas.face_index, atlas.bary), uv(ref_face, ref_bary), atol=1e-9)
    assert abs(inside.mean() - 0.468) < 0.03  # the atlas covers 46.8 % of the square


def test_mesh_to_map_matches_loop(mapper64, posed):
    maps = mapper64.mesh_to_map(posed[:1])
    atlas, faces = mapper64.atlas, mapper64.faces.numpy()
    v = posed[0].numpy()
    for r, c in zip(*np.nonzero(atlas.face_index >= 0)):
        expected = atlas.bary[r, c] @ v[faces[atlas.face_index[r, c]]]
        np.testing.assert_allclose(maps[0, :, r, c].numpy(), expected, atol=1e-12)
    assert torch.all(maps[0, :, ~mapper64.mask] == 0)


def test_sampling_is_grid_sample_where_the_footprint_is_clean(mapper64, posed):
    maps = mapper64.mesh_to_map(posed)
    ours = mapper64.sample_uv_vertices(maps)
    ref = nnf.grid_sample(maps, mapper64.vt_grid.expand(len(maps), 1, -1, 2), mode="bilinear",
                          padding_mode="zeros", align_corners=False)[:, :, 0]
    clean = torch.as_tensor(~mapper64.atlas.patched)
    assert clean.sum() > 500
    torch.testing.assert_close(ours[:, :, clean], ref[:, :, clean], atol=1e-12, rtol=0)


@pytest.mark.parametrize("sampling", mapper_mod.SAMPLING)
def test_constants_survive_and_weights_are_normalised(sampling, tmp_path):
    mapper = UVMapper("openhand-right", 64, cache_dir=tmp_path, sampling=sampling)
    ones = torch.ones(2, mapper.n_verts, 3, dtype=torch.float64)
    back = mapper.map_to_mesh(mapper.mesh_to_map(ones))
    torch.testing.assert_close(back, ones, atol=1e-9, rtol=0)
    total = torch.zeros(mapper.n_verts, dtype=torch.float64).index_add(0, mapper.copy_vertex,
                                                                       mapper.copy_weight)
    torch.testing.assert_close(total, torch.ones_like(total))


def test_bilinear_scheme_is_sample_uv_vertices_with_copies_averaged(tmp_path, posed):
    mapper = UVMapper("openhand-right", 64, cache_dir=tmp_path, sampling="bilinear")
    maps = mapper.mesh_to_map(posed)
    samples = mapper.sample_uv_vertices(maps) * mapper.copy_weight
    ref = maps.new_zeros(len(maps), 3, mapper.n_verts).index_add(2, mapper.copy_vertex, samples)
    torch.testing.assert_close(mapper.map_to_mesh(maps), ref.transpose(1, 2), atol=1e-12, rtol=0)


def _rows_dense(index, weight, n_verts, n_texels):
    out = np.zeros((n_verts, n_texels))
    np.add.at(out, (index[0], index[1]), weight)
    return out


def _reference_fit(t, atlas, ft):
    """UV vertex t's surface fit by loops: texels of the faces within 1, else 2 rings; a column per
    corner; determined when dropping t's column lowers the rank; weights = row t of lstsq(A, I)."""
    fi, bary = atlas.face_index.ravel(), atlas.bary.reshape(-1, 3)
    ring1 = {f for f in range(len(ft)) if t in ft[f]}
    ring2 = {f for f in range(len(ft)) if set(ft[f]) & set(ft[list(ring1)].ravel())}
    for patch in (ring1, ring2):
        tex = [k for k in range(len(fi)) if fi[k] in patch]
        unknown = sorted({int(u) for k in tex for u in ft[fi[k]]})
        if t not in unknown:
            continue
        A = np.zeros((len(tex), len(unknown)))
        for row, k in enumerate(tex):
            for corner, w in zip(ft[fi[k]], bary[k]):
                A[row, unknown.index(corner)] += w
        c = unknown.index(t)
        if np.linalg.matrix_rank(A) == np.linalg.matrix_rank(np.delete(A, c, axis=1)):
            continue
        w = np.linalg.lstsq(A, np.eye(len(tex)), rcond=None)[0][c]
        if np.linalg.norm(w) <= stencil_mod.FIT_MAX_GAIN:
            return np.array(tex), w
    return None


def test_fit_stencil_matches_slow_reference(model, mapper64):
    atlas = mapper64.atlas
    ft, n, n_tex = model.ft.astype(np.int64), model.n_verts, 64 * 64
    fit = _rows_dense(atlas.fit_index, atlas.fit_weight, n, n_tex)
    bilinear = _rows_dense(atlas.bilinear_index, atlas.bilinear_weight, n, n_tex)
    g = np.random.default_rng(0)
    picked = np.r_[g.choice(np.flatnonzero(atlas.fit_blend == 1), 6, replace=False),
                   g.choice(np.flatnonzero((atlas.fit_blend > 0) & (atlas.fit_blend < 1)), 6, replace=False)]
    for v in picked:
        fits = [(t, _reference_fit(t, atlas, ft)) for t in np.flatnonzero(atlas.copy_vertex == v)]
        ref = np.zeros(n_tex)
        inv_var = {t: 1 / (r[1] @ r[1]) for t, r in fits if r is not None}
        for t, r in fits:
            if r is not None:
                np.add.at(ref, r[0], r[1] * inv_var[t] / sum(inv_var.values()))
        lam = atlas.fit_blend[v]
        np.testing.assert_allclose(fit[v], lam * ref + (1 - lam) * bilinear[v], atol=1e-9)
        # lambda is the largest that keeps the noise gain at most bilinear's
        gain = lambda x: np.linalg.norm(x * ref + (1 - x) * bilinear[v])  # noqa: E731
        assert gain(lam) <= np.linalg.norm(bilinear[v]) + 1e-12
        assert lam == 1 or gain(min(lam + 1e-3, 1)) > np.linalg.norm(bilinear[v])


def test_fit_inverts_mesh_to_map_where_the_texels_determine_the_vertex(mapper64):
    g = torch.Generator().manual_seed(1)
    values = torch.randn(2, mapper64.n_verts, 3, generator=g, dtype=torch.float64)  # not a hand: any values
    back = mapper64.map_to_mesh(mapper64.mesh_to_map(values))
    exact = torch.as_tensor(mapper64.atlas.fit_blend == 1)
    assert exact.sum() > 20
    torch.testing.assert_close(back[:, exact], values[:, exact], atol=1e-9, rtol=0)


def test_fit_never_amplifies_noise_more_than_bilinear(mapper64, tmp_path, posed):
    a, n = mapper64.atlas, mapper64.n_verts
    gain = lambda w, i: np.sqrt(np.bincount(i[0], weights=w ** 2, minlength=n))  # noqa: E731
    assert np.all(gain(a.fit_weight, a.fit_index) <= gain(a.bilinear_weight, a.bilinear_index) + 1e-12)
    # and on a noisy map of posed hands the mean vertex error is lower
    errs = {}
    for sampling in mapper_mod.SAMPLING:
        mapper = UVMapper("openhand-right", 128, cache_dir=tmp_path, sampling=sampling)
        g = torch.Generator().manual_seed(2)
        maps = mapper.mesh_to_map(posed)
        noisy = maps + torch.randn(maps.shape, generator=g, dtype=torch.float64) * 1e-3  # 1 mm per texel
        errs[sampling] = (mapper.map_to_mesh(noisy) - posed).norm(dim=-1).mean()
    assert errs["fit"] < errs["bilinear"]


def test_affine_fit_reproduces_planes():
    g = np.random.default_rng(0)
    src = g.integers(-3, 4, size=(10, 2)).astype(float)
    src = src[np.argsort(np.hypot(*src.T))]
    target = np.array([2.0, -1.5])
    w = stencil_mod._affine_fit(target, src)
    f = lambda p: 0.3 + 1.5 * p[..., 0] - 0.7 * p[..., 1]  # noqa: E731
    assert w @ f(src) == pytest.approx(f(target), abs=1e-9)
    collinear = np.c_[np.arange(5.0), np.zeros(5)]
    assert stencil_mod._affine_fit(np.array([0.0, 3.0]), collinear).tolist() == [1, 0, 0, 0, 0]


@pytest.mark.parametrize("sampling, res, mean_mm, max_mm", [
    ("bilinear", 64, 0.7, 6.0), ("bilinear", 128, 0.3, 3.0), ("fit", 64, 0.6, 6.0), ("fit", 128, 0.22, 3.0),
    ("fit", 256, 0.07, 1.5)])
def test_round_trip_error(sampling, res, mean_mm, max_mm, posed, tmp_path):
    mapper = UVMapper("openhand-right", res, cache_dir=tmp_path, sampling=sampling)
    err = (mapper.map_to_mesh(mapper.mesh_to_map(posed)) - posed).norm(dim=-1) * 1000
    assert err.mean() < mean_mm and err.max() < max_mm
    assert mapper.atlas.dropped.sum() < 30


def test_cache_key_changes_with_the_algorithm_version(model, monkeypatch):
    key = mapper_mod._atlas_key(model.vt, model.ft, model.faces, 64)
    monkeypatch.setattr(mapper_mod, "CACHE_VERSION", mapper_mod.CACHE_VERSION + 1)
    assert mapper_mod._atlas_key(model.vt, model.ft, model.faces, 64) != key
    monkeypatch.undo()
    monkeypatch.setattr(stencil_mod, "FIT_MAX_GAIN", 2.0)
    assert mapper_mod._atlas_key(model.vt, model.ft, model.faces, 64) != key


def test_disk_cache_is_reused_and_survives_corruption(tmp_path, model):
    mapper_mod._load_or_build.cache_clear()
    first = UVMapper(model, 16, cache_dir=tmp_path)
    files = list(tmp_path.glob("atlas_*.npz"))
    assert len(files) == 1
    mapper_mod._load_or_build.cache_clear()
    second = UVMapper(model, 16, cache_dir=tmp_path)
    assert np.array_equal(first.atlas.sample_weight, second.atlas.sample_weight)
    files[0].write_bytes(b"not an npz")
    mapper_mod._load_or_build.cache_clear()
    third = UVMapper(model, 16, cache_dir=tmp_path)
    assert np.array_equal(first.atlas.face_index, third.atlas.face_index)
    assert np.load(files[0])["face_index"].shape == (16, 16)


def test_left_hand_shares_the_atlas(tmp_path):
    left = UVMapper("openhand-left", 32, cache_dir=tmp_path)
    right = UVMapper("openhand-right", 32, cache_dir=tmp_path)
    assert torch.equal(left.mask, right.mask)


@pytest.mark.parametrize("sampling", mapper_mod.SAMPLING)
def test_gradcheck(sampling, tmp_path):
    mapper = UVMapper("openhand-right", 16, cache_dir=tmp_path, sampling=sampling)
    g = torch.Generator().manual_seed(0)
    values = torch.rand(1, mapper.n_verts, 1, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(mapper.mesh_to_map, (values,), fast_mode=True)
    maps = torch.rand(2, 2, 16, 16, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(mapper.map_to_mesh, (maps,), fast_mode=True)


def test_bad_input(mapper64):
    with pytest.raises(ValueError, match=r"values: expected shape \(B, 1646, C\), got \(2, 10, 3\)"):
        mapper64.mesh_to_map(torch.zeros(2, 10, 3))
    with pytest.raises(ValueError, match=r"maps: expected shape \(B, C, 64, 64\), got \(1, 3, 32, 32\)"):
        mapper64.map_to_mesh(torch.zeros(1, 3, 32, 32))
    with pytest.raises(ValueError, match="float dtype"):
        mapper64.mesh_to_map(torch.zeros(1, 1646, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="resolution: expected >= 4"):
        UVMapper("openhand-right", 2, cache_dir=False)
    with pytest.raises(ValueError, match=r"sampling: expected one of \('fit', 'bilinear'\), got 'nearest'"):
        UVMapper("openhand-right", 64, cache_dir=False, sampling="nearest")


def test_default_cache_dir_is_never_inside_an_installed_package(monkeypatch, tmp_path):
    from graspeval import paths

    monkeypatch.delenv("UVGRASP_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(paths, "IN_CHECKOUT", False)
    assert mapper_mod.default_cache_dir() == tmp_path / ".cache" / "uvgrasp" / "uv"
    monkeypatch.setattr(paths, "IN_CHECKOUT", True)
    assert mapper_mod.default_cache_dir() == paths.REPO_ROOT / ".cache" / "uv"
    monkeypatch.setenv("UVGRASP_CACHE_DIR", str(tmp_path / "c"))
    assert mapper_mod.default_cache_dir() == tmp_path / "c" / "uv"
