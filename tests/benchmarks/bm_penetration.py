"""Benchmark: PD + SIV + contact per sample, graspeval vs the plain trimesh approach of the references."""

from __future__ import annotations

import time

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from graspeval.geometry.inside import winding_number
from graspeval.geometry.voxel import count_inside, surface_voxel_points
from graspeval.metrics.penetration import ObjectGeometry, PenetrationConfig, hand_object_metrics, siv_exact
from graspeval.paths import HANDS_DIR, OBJECTS_DIR

from graspeval.report.benchmark_section import machine_description, write_section

N_SAMPLES = 8
TARGET_DEPTHS_M = (0.002, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.01)
COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"


def _inputs():
    obj_path, hand_path = OBJECTS_DIR / "006_mustard_bottle" / "mesh.npz", HANDS_DIR / "openhand_right.npz"
    if obj_path.exists() and hand_path.exists():
        o, h = np.load(obj_path), np.load(hand_path)
        return "006_mustard_bottle (mesh.npz) and openhand_right v_template / faces_closed", (
            o["vertices"].astype(np.float64), o["faces"].astype(np.int64),
            h["v_template"].astype(np.float64), h["faces_closed"].astype(np.int64))
    ob = trimesh.creation.icosphere(subdivisions=5, radius=0.05)  # 20k faces, near the YCB 16k
    hand = trimesh.creation.capsule(height=0.12, radius=0.02, count=[40, 40])
    return "icosphere object and capsule hand proxy", (ob.vertices, ob.faces, hand.vertices, hand.faces)


def _placements(obj, hand_v, hand_f):
    """Seeded hand poses pushed into the object until PD reaches each target depth (bisection)."""
    rng = np.random.default_rng(0)
    centre = obj.vertices.mean(axis=0)
    out = []
    for depth in TARGET_DEPTHS_M[:N_SAMPLES]:
        rot = Rotation.random(random_state=rng).as_matrix()
        v0 = (hand_v - hand_v.mean(axis=0)) @ rot.T
        direction = rng.normal(size=3)
        direction[2] *= 0.3
        direction /= np.linalg.norm(direction)
        lo, hi = 0.0, 0.3  # distance of the hand centre from the object centre along direction
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            pd = hand_object_metrics(v0 + centre + mid * direction, hand_f, obj).pd_m
            lo, hi = (mid, hi) if pd > depth else (lo, mid)
        out.append(v0 + centre + hi * direction)
    return out


def _plain_trimesh(obj_v, obj_f, hand_v, hand_f):
    """What obman / GraspTTA code does per sample: trimesh meshes, contains, closest_point, voxelized."""
    obj_mesh = trimesh.Trimesh(obj_v, obj_f)
    hand_mesh = trimesh.Trimesh(hand_v, hand_f)
    inside = obj_mesh.contains(hand_v)
    _, dist, _ = trimesh.proximity.closest_point(obj_mesh, hand_v)
    pd = float(dist[inside].max()) if inside.any() else 0.0
    pts = obj_mesh.voxelized(pitch=0.005).points
    siv = hand_mesh.contains(pts).sum() * 0.005**3
    contact = dist <= 0.004
    return pd, siv, contact, bool(inside.any() or (dist <= 0.005).any())


def _time(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - t) * 1e3


def test_bm_penetration():
    what, (obj_v, obj_f, hand_v, hand_f) = _inputs()
    obj, build_ms = _time(ObjectGeometry, obj_v, obj_f)
    _, vox_ms = _time(obj.solid_voxels, 80)
    _, surf_ms = _time(surface_voxel_points, obj_v, obj_f, 0.005)
    samples = _placements(obj, hand_v, hand_f)
    legacy = PenetrationConfig(siv_mode="legacy-surface")
    rows, t_plain, t_legacy, t_default = [], [], [], []
    for v in samples:
        (pd_p, siv_p, contact_p, inc_p), ms_p = _time(_plain_trimesh, obj_v, obj_f, v, hand_f)
        m_l, ms_l = _time(hand_object_metrics, v, hand_f, obj, legacy)
        m_d, ms_d = _time(hand_object_metrics, v, hand_f, obj)
        exact = siv_exact(v, hand_f, obj_v, obj_f)
        t_plain.append(ms_p), t_legacy.append(ms_l), t_default.append(ms_d)
        assert abs(m_l.pd_m - pd_p) < 1e-5 and m_l.in_contact == inc_p
        # trimesh re-casts "broken" points along an unseeded random direction; legacy-surface along a seeded one
        assert abs(m_l.siv_m3 - siv_p) <= 0.005**3 + 1e-12
        assert (m_l.contact_vertices != contact_p).sum() <= 2  # trimesh's distances are ~1e-6 m off
        rows.append(f"| {pd_p * 1e3:.3f} | {m_d.pd_m * 1e3:.3f} | {siv_p * 1e6:.3f} | {m_l.siv_m3 * 1e6:.3f} "
                    f"| {m_d.siv_m3 * 1e6:.3f} | {exact * 1e6:.3f} | {contact_p.sum()} | {m_d.contact_vertices.sum()} "
                    f"| {ms_p:.0f} | {ms_l:.1f} | {ms_d:.1f} |")
    # Inside test of the SIV candidates against the closed hand: column scanline vs winding number.
    v = samples[len(samples) // 2]
    vox = obj.solid_voxels(80)
    _, scan_ms = _time(count_inside, vox, v, hand_f)
    c = [vox.centres(a) for a in range(3)]
    lo, hi = v.min(0), v.max(0)
    grid = np.stack(np.meshgrid(*c, indexing="ij"), -1)[vox.occupied]
    cand = grid[((grid >= lo) & (grid <= hi)).all(1)]
    w, wind_ms = _time(winding_number, cand, v, hand_f)
    assert int((w >= 0.5).sum()) == count_inside(vox, v, hand_f)
    mp, ml, md = np.median(t_plain), np.median(t_legacy), np.median(t_default)
    md_text = f"""
Machine: {machine_description()}. Command: `{COMMAND}`.
Inputs: {what}; {len(hand_v)} hand vertices, {len(hand_f)} closed-hand faces, {len(obj_f)} object faces;
{len(samples)} seeded hand placements pushed in to PD targets {TARGET_DEPTHS_M[0]*1e3:.0f}-{TARGET_DEPTHS_M[-1]*1e3:.0f} mm.

| approach (per sample, median) | ms / sample | ratio vs plain |
|---|---|---|
| plain trimesh (contains, closest_point, voxelized(0.005) per sample, as obman / GraspTTA) | {mp:.0f} | 1 |
| graspeval, same protocol (`siv_mode="legacy-surface"`) | {ml:.1f} | {mp / ml:.0f}x faster |
| graspeval default (winding inside, exact distance, solid 80^3 SIV) | {md:.1f} | {mp / md:.0f}x faster |

One-time per object (reused across samples): ObjectGeometry {build_ms:.0f} ms, solid 80^3 voxels {vox_ms:.0f} ms;
per sample in legacy-surface (the posed object is voxelised, as the reference does): surface voxels {surf_ms:.0f} ms. SIV inside test of the {len(cand)} candidate voxel centres against the hand:
column scanline {scan_ms:.1f} ms vs winding number {wind_ms:.0f} ms (same count).
Numbers agree: legacy PD within 1e-5 m, legacy SIV within one voxel (trimesh's unseeded retry direction), contact
vertices within 2 per sample.

| PD plain mm | PD default mm | SIV plain cm^3 | SIV legacy cm^3 | SIV solid cm^3 | SIV exact cm^3 | contact plain | contact ours | plain ms | legacy ms | default ms |
|---|---|---|---|---|---|---|---|---|---|---|
""" + "\n".join(rows)
    write_section("penetration: PD + SIV + contact", md_text)
    print(md_text)
