"""Tests of uvmodel.data.sdf: grid values and lookup against the exact distance to a sphere, gradients, cache."""

import numpy as np
import pytest
import torch
import trimesh

from uvmodel.data.sdf import SDFConfig, compute_sdf_grid, load_or_compute_sdf, sdf_lookup

RADIUS = 0.05
CONFIG = SDFConfig(resolution=32, n_surface_samples=20_000)


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


@pytest.fixture(scope="module")
def grid(sphere):
    return compute_sdf_grid(*sphere, CONFIG)


def _lattice(grid):
    axes = [np.linspace(grid.lo[i], grid.hi[i], grid.values.shape[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_grid_matches_exact_sphere_distance_near_the_surface(grid):
    points = _lattice(grid)
    exact = np.linalg.norm(points, axis=1) - RADIUS
    near = np.abs(exact) < CONFIG.band_m * 0.9
    error = np.abs(grid.values.ravel()[near] - exact[near])
    # facets of the icosphere (< 0.05 mm); a nearest triangle missed by the sparse test samples (< 1 mm, rare)
    assert np.median(error) < 1e-4 and error.max() < 1e-3
    # farther out the distance transform's extension stays within a few millimetres, sign exact
    assert np.abs(grid.values.ravel() - exact).max() < 0.008
    assert np.array_equal(grid.values.ravel() < 0, exact < 0)


def test_lookup_interpolates_between_grid_points(grid):
    rng = np.random.default_rng(0)
    direction = rng.normal(size=(300, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = rng.uniform(RADIUS - 0.01, RADIUS + 0.01, size=(300, 1))
    points = torch.tensor(direction * radius)[None]
    values = sdf_lookup(grid.to_torch(torch.float64), points)[0].numpy()
    spacing = grid.spacing.max()
    assert np.abs(values - (radius[:, 0] - RADIUS)).max() < 0.05 * spacing + 2e-4


def test_batched_lookup_equals_one_grasp_at_a_time(grid):
    """All B grasps' points against the one volume equal B lookups of one grasp each, values and gradients
    bit for bit (float32, as grasp synthesis runs)."""
    sdf = grid.to_torch(torch.float32)
    points = (torch.rand(5, 200, 3, generator=torch.Generator().manual_seed(2)) - 0.5) * 0.2
    batched = points.clone().requires_grad_(True)
    values = sdf_lookup(sdf, batched)
    (values * torch.arange(1.0, 201.0)).sum().backward()
    for b in range(5):
        one = points[b:b + 1].clone().requires_grad_(True)
        ref = sdf_lookup(sdf, one)
        (ref * torch.arange(1.0, 201.0)).sum().backward()
        assert torch.equal(values[b], ref[0].detach()) and torch.equal(batched.grad[b], one.grad[0])


def test_lookup_outside_the_grid_is_positive_and_grows(grid):
    far = torch.tensor([[[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]], dtype=torch.float64)
    values = sdf_lookup(grid.to_torch(torch.float64), far)[0]
    assert values[0] > 0.4 and values[1] - values[0] == pytest.approx(0.5, abs=1e-9)


def test_lookup_gradcheck_and_gradient_points_outwards(grid):
    sdf = grid.to_torch(torch.float64)
    points = torch.tensor([[[0.031, 0.022, -0.017], [0.0, -0.058, 0.004]]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: sdf_lookup(sdf, p), (points,), eps=1e-6, atol=1e-4)
    sdf_lookup(sdf, points).sum().backward()
    radial = points.detach() / points.detach().norm(dim=-1, keepdim=True)
    cosine = torch.nn.functional.cosine_similarity(points.grad, radial, dim=-1)
    assert (cosine > 0.95).all()


def test_cache_round_trip(sphere, tmp_path):
    first = load_or_compute_sdf(*sphere, CONFIG, cache_dir=tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    second = load_or_compute_sdf(*sphere, CONFIG, cache_dir=tmp_path)
    assert np.array_equal(first.values, second.values) and np.array_equal(first.lo, second.lo)


def test_bad_inputs_raise(grid, sphere):
    with pytest.raises(ValueError, match=r"points: expected shape \(B, P, 3\)"):
        sdf_lookup(grid.to_torch(), torch.zeros(4, 3))
    with pytest.raises(ValueError, match="resolution"):
        SDFConfig(resolution=2)
    with pytest.raises(ValueError, match="faces"):
        compute_sdf_grid(sphere[0], np.zeros((0, 3), dtype=int))
