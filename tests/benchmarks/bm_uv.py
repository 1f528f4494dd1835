"""Benchmarks of uvmodel.uv: round-trip error at 64/128/256 on 1,000 posed hands, contact-region speed-up, pictures."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from graspeval.metrics.penetration import ObjectGeometry
from uvmodel.hand import HandLayer
from uvmodel.render import render_mesh
from uvmodel.uv import UVMapper, contact_from_map, contact_labels, contact_map, coordinate_map, texture_map
from uvmodel.uv.contact_speed import contact_terms, grow_region

from graspeval.report.benchmark_section import machine_description, write_section
from _uv_scenes import IMAGE_SIZE, make_scenes

OUT = Path(__file__).resolve().parents[2] / "reports" / "uv"
COMMAND = "make bench  (.venv/bin/python -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s)"
N_HANDS = 1000
N_CONTACT = 40


def _posed_hands(n: int, seed: int = 0) -> torch.Tensor:
    """(n, V, 3) float64: random joint rotations (+-0.4 rad per axis, global +-pi) and shapes (|beta| <= 1)."""
    layer = HandLayer("openhand-right", dtype=torch.float64)
    g = torch.Generator().manual_seed(seed)
    pose = (torch.rand(n, 16, 3, generator=g, dtype=torch.float64) - 0.5) * 0.8
    pose[:, 0] = (torch.rand(n, 3, generator=g, dtype=torch.float64) - 0.5) * 2 * np.pi
    betas = (torch.rand(n, layer.n_shape, generator=g, dtype=torch.float64) - 0.5) * 2
    return layer(pose, betas).verts


NOISE_MM = (0.1, 0.3, 1.0, 3.0)  # i.i.d. Gaussian noise per texel and channel of the xyz map


def _noise_gain(mapper: UVMapper) -> torch.Tensor:
    """(V,) 2-norm of each vertex's stencil row: its error std per unit i.i.d. texel noise."""
    return torch.zeros(mapper.n_verts, dtype=torch.float64).index_add(
        0, mapper.stencil_index[0], mapper.stencil_weight ** 2).sqrt()


def _round_trip(verts: torch.Tensor, res: int) -> tuple[list[str], list[str]]:
    """Table rows (clean, noisy) of both sampling schemes at resolution ``res``."""
    mappers = {s: UVMapper("openhand-right", res, sampling=s) for s in ("bilinear", "fit")}
    clean = {s: [] for s in mappers}
    noisy = {(s, sd): [] for s in mappers for sd in NOISE_MM}
    ms = dict.fromkeys(mappers, 0.0)
    g = torch.Generator().manual_seed(res)
    for chunk in verts.split(100):
        maps = mappers["fit"].mesh_to_map(chunk)
        for s, mapper in mappers.items():
            start = time.perf_counter()
            back = mapper.map_to_mesh(mapper.mesh_to_map(chunk))
            ms[s] += (time.perf_counter() - start) / len(verts) * 1000
            clean[s].append((back - chunk).norm(dim=-1) * 1000)
        for sd in NOISE_MM:
            noise = torch.randn(maps.shape, generator=g, dtype=torch.float64) * (sd / 1000)
            for s, mapper in mappers.items():  # the same noisy maps for both schemes
                noisy[(s, sd)].append(((mapper.map_to_mesh(maps + noise) - chunk).norm(dim=-1) * 1000).mean())
    rows, noise_rows = [], []
    for s, mapper in mappers.items():
        e, a = torch.cat(clean[s]), mapper.atlas
        exact = f"{(a.fit_blend == 1).mean():.1%}" if s == "fit" else "-"
        rows.append(f"| {res} | {s} | {int(mapper.mask.sum()):,} | {int(a.patched.sum())} / {int(a.dropped.sum())} "
                    f"| {exact} | {e.mean():.4f} | {e.quantile(0.99):.3f} | {e.max():.3f} | {ms[s]:.2f} |")
        gain = _noise_gain(mapper)
        noise_rows.append(f"| {res} | {s} | {gain.mean():.3f} / {gain.max():.3f} | "
                          + " | ".join(f"{torch.stack(noisy[(s, sd)]).mean():.3f}" for sd in NOISE_MM) + " |")
        print(rows[-1], noise_rows[-1], sep="\n")
    return rows, noise_rows


def test_round_trip_error():
    verts = _posed_hands(N_HANDS)
    rows = ["| R | sampling | atlas texels | bilinear patched / dropped UV vertices | exact vertices (lambda = 1) "
            "| mean (mm) | p99 (mm) | max (mm) | ms per hand (both ways) |", "|---|---|---|---|---|---|---|---|---|"]
    noise_rows = ["| R | sampling | noise gain mean / max | " + " | ".join(f"sigma {sd} mm" for sd in NOISE_MM) + " |",
                  "|---|---|---|" + "---|" * len(NOISE_MM)]
    for res in (64, 128, 256):
        clean, noisy = _round_trip(verts, res)
        rows += clean
        noise_rows += noisy
    body = (f"{N_HANDS} open hands (random pose within +-0.4 rad per joint axis, random global rotation, "
            "betas in [-1, 1]), float64, mesh -> `UVMapper.mesh_to_map` -> `map_to_mesh` -> vertex error "
            "over all 1,646 vertices, for both sampling schemes of `map_to_mesh` (`uvmodel.uv.stencil`). "
            "`bilinear`: `grid_sample` taps with off-surface taps patched by a local plane, seam copies "
            "averaged; its error is first order in the texel size, because the map is only piecewise "
            "linear. `fit` (the default): per vertex, the least-squares piecewise-linear fit to the "
            "texels of its own triangles (exact where they determine the vertex: the 'exact vertices' "
            "column), blended towards `bilinear` only as far as needed for the per-vertex noise gain "
            "never to exceed bilinear's. The goal was a mean below 0.1 mm at 256.\n\n"
            + "\n".join(rows)
            + "\n\nNoisy maps, as a network's prediction: the same maps plus i.i.d. Gaussian noise of "
            "standard deviation sigma on every texel and channel (x, y, z in metres), the same noise for "
            "both schemes; mean vertex error in mm. Noise gain: the 2-norm of each vertex's stencil "
            "row, i.e. its error standard deviation per channel per unit of texel noise.\n\n"
            + "\n".join(noise_rows) + f"\n\n{machine_description()}; timings indicative (shared machine). "
            f"Command: `{COMMAND}`.")
    write_section("UV map round trip (uvmodel.uv)", body)


def _contact_setup(scenes, mapper):
    """Per scene: sphere geometry, GT contact vertices, M_con, region vertices read back from it."""
    sphere_v = scenes.sphere_verts().numpy()
    out = []
    for k in range(len(scenes.verts)):
        obj = ObjectGeometry(sphere_v[k], scenes.sphere_faces.numpy())
        hand = scenes.verts[k].numpy()
        gt = contact_labels(hand, sphere_v[k], scenes.sphere_faces.numpy())
        m_con = contact_map(mapper, torch.as_tensor(gt)[None])
        back = contact_from_map(mapper, m_con.double())[0].numpy()
        region = grow_region(mapper.faces.numpy(), np.flatnonzero(back), mapper.n_verts, rings=2)
        out.append((obj, hand, gt, region))
    return out


def test_contact_region_speed():
    scenes = make_scenes(N_CONTACT, seed=5)
    mapper = UVMapper("openhand-right", 256)
    setup = _contact_setup(scenes, mapper)
    t_full = t_region = 0.0
    same_pene = same_contact = covered = 0
    sizes = []
    for _ in range(3):  # repeats; each is timed
        for obj, hand, gt, region in setup:
            t0 = time.perf_counter()
            full = contact_terms(hand, obj)
            t1 = time.perf_counter()
            part = contact_terms(hand, obj, region)
            t_region += time.perf_counter() - t1
            t_full += t1 - t0
            covered += set(np.flatnonzero(gt)) <= set(region.tolist())
            same_pene += abs(full.penetration_m - part.penetration_m) < 1e-12
            same_contact += np.array_equal(full.contact, part.contact)
            sizes.append(len(region))
    n = 3 * len(setup)
    body = (f"{N_CONTACT} hands closed around spheres (radius 3-4.5 cm, deepest vertex 2 mm inside), "
            "graspeval's winding-number inside test + exact surface distance (L_pene and the 4 mm contact "
            "vertices) over all 1,646 hand vertices versus only the region read back from the contact "
            "mask M_con at R = 256 (ground-truth mask: `contact_from_map` >= 0.5, grown by 2 rings), "
            "3 repeats.\n\n"
            "| | whole hand | contact region |\n|---|---|---|\n"
            f"| vertices tested (mean) | 1,646 | {np.mean(sizes):.0f} |\n"
            f"| ms per sample | {t_full / n * 1000:.2f} | {t_region / n * 1000:.2f} |\n\n"
            f"Speed-up {t_full / t_region:.1f}x. Agreement: region holds every contact vertex in "
            f"{covered}/{n}; same L_pene in {same_pene}/{n}, same contact set in {same_contact}/{n}. "
            "(The paper reports about 5x.)\n\n"
            f"{machine_description()}. Command: `{COMMAND}`.")
    print(body)
    write_section("UV contact region vs whole hand (uvmodel.uv)", body)


def _to_png(t: torch.Tensor) -> np.ndarray:
    return (t.permute(1, 2, 0).clamp(0, 1).numpy() * 255).astype(np.uint8)


def _write_paragraph(path: Path, paragraph: str) -> None:
    """Replace the paragraph of ``path`` that starts like ``paragraph`` (its first word), or append it;
    the rest of the file (paragraphs written by others) is kept."""
    text = path.read_text() if path.exists() else "# UV maps of synthetic samples\n"
    parts = text.rstrip("\n").split("\n\n")
    head = paragraph.split(" ", 1)[0]
    hit = [k for k, part in enumerate(parts) if part.startswith(head)]
    if hit:
        parts[hit[0]] = paragraph
    else:
        parts.insert(1, paragraph)
    path.write_text("\n\n".join(parts) + "\n")


def test_pictures():
    """reports/uv/samples.png: per row image, P as colours, M_con, texture map (visible texels)."""
    scenes = make_scenes(4, seed=1)
    mapper = UVMapper("openhand-right", 256)
    skin = np.asarray(Image.open(Path(__file__).resolve().parents[2] / "assets/hands/openhand_skin.png")
                      .convert("RGB"), dtype=np.float64) / 255
    skin = torch.nn.functional.interpolate(torch.tensor(skin).permute(2, 0, 1)[None], size=(256, 256), mode="area")
    colours = mapper.map_to_mesh(skin.expand(4, -1, -1, -1)).clamp(0, 1)
    sphere = scenes.sphere_verts()
    verts = torch.cat([scenes.verts, sphere], 1)
    faces = torch.cat([mapper.faces, scenes.sphere_faces + mapper.n_verts])
    grey = torch.tensor([0.35, 0.5, 0.8], dtype=torch.float64).expand_as(sphere)
    image = render_mesh(verts, faces, scenes.K, IMAGE_SIZE, vertex_colors=torch.cat([colours, grey], 1)).image
    P = coordinate_map(mapper, scenes.verts, scenes.K, IMAGE_SIZE, scenes.joints[:, 0, 2])
    gt = [contact_labels(v, s, scenes.sphere_faces.numpy()) for v, s in zip(scenes.verts.numpy(), sphere.numpy())]
    m_con = contact_map(mapper, torch.as_tensor(np.stack(gt)))
    tex = texture_map(mapper, image, scenes.verts, scenes.K, occluders=(sphere, scenes.sphere_faces))
    rows = []
    for k in range(4):
        p = (P[k] * 0.5 + 0.5) * mapper.mask
        con = torch.stack([m_con[k], m_con[k], m_con[k]]).double() * 0.8 + 0.2 * mapper.mask
        rows.append(torch.cat([image[k], p, con, tex.texture[k]], 2))
    OUT.mkdir(parents=True, exist_ok=True)
    Image.fromarray(_to_png(torch.cat(rows, 1))).save(OUT / "samples.png")
    _write_paragraph(
        OUT / "README.md", "`samples.png` (written by `tests/benchmarks/bm_uv.py`): one row "
        "per sample: the rendered image (hand + sphere, 256 x 256), the coordinate map P at R = 256 with "
        "(u, v, d) * 0.5 + 0.5 as (R, G, B), the contact mask M_con (white; the atlas in dark grey) and the "
        "texture map T (image colours of the visible texels only).")
    assert (OUT / "samples.png").is_file()
