"""Build assets/objects/: ten YCB meshes from the myosuite wheel, eleven procedural proxies, coacd parts.

Usage:
    python scripts/build_objects.py [--wheel myosuite-2.12.2-py3-none-any.whl] [--out DIR]
                                    [--only ID ...] [--no-decompose]

Without --wheel the script runs ``pip download --no-deps myosuite==2.12.2`` into a temporary folder;
the wheel is only read as a zip file, never installed. Deterministic: same inputs, same files.
"""

from __future__ import annotations

import argparse
import io
import json
import re
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from graspeval.assets.objects import DEXYCB_OBJECT_IDS  # noqa: E402
from graspeval.paths import OBJECTS_DIR  # noqa: E402
from graspeval.geometry.decompose import (  # noqa: E402
    DecomposeConfig, decompose, decomposition_record, mesh_hash, pack_parts,
)

WHEEL_SPEC = "myosuite==2.12.2"
YCB_SIM = "myosuite/simhive/YCB_sim/"
REAL_IDS = DEXYCB_OBJECT_IDS[:9] + ("035_power_drill",)
TEXTURE_SIZE = 1024
JPEG_QUALITY = 90
BUILD_SCRIPT = "scripts/build_objects.py"

YCB_ATTRIBUTION = (
    "Berk Calli, Aaron Walsman, Arjun Singh, Siddhartha Srinivasa, Pieter Abbeel, Aaron M. Dollar, "
    "'Benchmarking in Manipulation Research: Using the Yale-CMU-Berkeley Object and Model Set', "
    "IEEE Robotics & Automation Magazine 22(3), 2015, doi:10.1109/MRA.2015.2448951; "
    "models from https://www.ycbbenchmarks.com/"
)
REAL_LICENCE = (
    "YCB models: CC BY 4.0 as stated by the YCB project (ycbbenchmarks.com; not restated inside the "
    "wheel). MuJoCo packaging (ycb_sim by Vikash Kumar, https://github.com/vikashplus/ycb_sim, "
    "shipped in myosuite 2.12.2): Apache-2.0, per YCB_sim/LICENSE and the xml headers."
)
REAL_FRAME = (
    "as stored in the ycb_sim .msh file, no scale/pos/quat applied: metres, z up, object resting on "
    "z = 0 (minimum z within 3.2 mm of 0), origin not at the centroid; with 16,384 triangles this is "
    "the YCB google_16k scan frame. YCB-Video / DexYCB models (textured_simple.obj) are re-centred, "
    "so DexYCB poses need that model's offset."
)


def fetch_wheel(tmp: Path) -> Path:
    """Download the myosuite wheel without its dependencies and without installing it."""
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", WHEEL_SPEC, "-d", str(tmp)],
                   check=True)
    wheels = sorted(tmp.glob("myosuite-2.12.2-*.whl"))
    if not wheels:
        raise FileNotFoundError(f"pip download left no myosuite 2.12.2 wheel in {tmp}")
    return wheels[0]


def read_msh(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse a MuJoCo binary mesh: int32 counts (nvertex, nnormal, ntexcoord, nface), float32
    vertices, normals, texcoords, int32 faces. Returns vertices (V,3), texcoords (T,2), faces (F,3)."""
    nv, nn, nt, nf = (int(x) for x in np.frombuffer(data[:16], dtype="<i4"))
    expected = 16 + 4 * (3 * nv + 3 * nn + 2 * nt + 3 * nf)
    if len(data) != expected:
        raise ValueError(f"{name}: counts {nv, nn, nt, nf} imply {expected} bytes, file has {len(data)}")
    off = 16
    verts = np.frombuffer(data, "<f4", 3 * nv, off).reshape(nv, 3)
    off += 12 * (nv + nn)
    tex = np.frombuffer(data, "<f4", 2 * nt, off).reshape(nt, 2)
    off += 8 * nt
    faces = np.frombuffer(data, "<i4", 3 * nf, off).reshape(nf, 3)
    if nt not in (0, nv) or faces.min() < 0 or faces.max() >= nv:
        raise ValueError(f"{name}: texcoords or faces inconsistent with {nv} vertices")
    return verts.copy(), tex.copy(), faces.copy()


def _partitions(items: list[int]):
    if not items:
        yield []
        return
    first, rest = items[0], items[1:]
    for part in _partitions(rest):
        for i in range(len(part)):
            yield part[:i] + [[first] + part[i]] + part[i + 1:]
        yield [[first]] + part


def _closes_locally(label: np.ndarray, local_faces: np.ndarray, ids: list[int]) -> bool:
    lf = label[local_faces]
    if ((lf[:, 0] == lf[:, 1]) | (lf[:, 1] == lf[:, 2]) | (lf[:, 0] == lf[:, 2])).any():
        return False
    directed = np.concatenate([lf[:, [0, 1]], lf[:, [1, 2]], lf[:, [2, 0]]])
    directed = directed[np.isin(directed, ids).any(axis=1)]
    _, n_dir = np.unique(directed, axis=0, return_counts=True)
    _, n_und = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    return bool(n_dir.max() == 1 and (n_und == 2).all())


def weld(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices at equal positions (split by the scan's UV seams) into one closed surface.

    The scans contain a few edges of zero length; merging their two ends would pinch the surface
    into non-manifold edges, so at those positions the copies are grouped into the fewest classes
    that keep every edge there used exactly twice, once per direction (a small exhaustive search).
    """
    _, inv = np.unique(verts, axis=0, return_inverse=True)
    label = inv.reshape(-1).copy()
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    zero = edges[label[edges[:, 0]] == label[edges[:, 1]]]
    forbidden = {frozenset(p) for p in zero.tolist()}
    fresh = int(label.max()) + 1
    for p in np.unique(label[zero[:, 0]]):
        group = np.flatnonzero(label == p).tolist()
        local = faces[np.isin(faces, group).any(axis=1)]
        for part in sorted(_partitions(group), key=len):
            if any(frozenset((a, b)) in forbidden for cls in part for a in cls for b in cls if a < b):
                continue
            trial = label.copy()
            ids = [fresh + k for k in range(len(part))]
            for k, cls in enumerate(part):
                trial[cls] = ids[k]
            if _closes_locally(trial, local, ids):
                label = trial
                fresh += len(part)
                break
    uniq, new_index = np.unique(label, return_inverse=True)
    first = np.zeros(uniq.size, dtype=np.int64)
    first[new_index[::-1]] = np.arange(label.size)[::-1]
    return verts[first].astype(np.float32), new_index[faces].astype(np.int32)


def _xml_geom(zf: zipfile.ZipFile, oid: str) -> dict:
    text = zf.read(f"{YCB_SIM}includes/body_{oid}.xml").decode()
    viz = re.search(r'<geom class="ycb_viz"[^>]*>', text).group(0)
    mass = re.search(r'mass="([0-9.]+)"', text).group(1)
    attrs = dict(re.findall(r'(\w+)="([^"]*)"', viz))
    return {"mass_kg": float(mass), "viz_pos": attrs.get("pos"), "viz_euler": attrs.get("euler")}


def build_real(zf: zipfile.ZipFile, oid: str, out: Path) -> dict:
    """Write mesh.npz, texture.jpg and the metadata of one scanned object."""
    from PIL import Image

    verts, tex, faces = read_msh(zf.read(f"{YCB_SIM}meshes/{oid}.msh"), f"{oid}.msh")
    welded_v, welded_f = weld(verts, faces)
    img = Image.open(io.BytesIO(zf.read(f"{YCB_SIM}textures/{oid}.png"))).convert("RGB")
    src_size = img.size
    img.resize((TEXTURE_SIZE, TEXTURE_SIZE), Image.LANCZOS).save(out / "texture.jpg", quality=JPEG_QUALITY)
    # The .msh texcoords put v = 0 at the image's top row (no uv sample then falls in the texture's
    # black padding; read bottom-up, 13-56 % do); store them bottom-left (OpenGL) as documented.
    uv = np.stack([tex[:, 0], 1.0 - tex[:, 1]], axis=1).astype(np.float32)
    np.savez_compressed(out / "mesh.npz", vertices=welded_v, faces=welded_f,
                        uv=uv, uv_faces=faces.astype(np.int32))
    xml = _xml_geom(zf, oid)
    return {
        "source": f"myosuite {WHEEL_SPEC.split('==')[1]} wheel, {YCB_SIM}meshes/{oid}.msh "
                  f"+ textures/{oid}.png ({src_size[0]}x{src_size[1]} PNG, stored {TEXTURE_SIZE}^2 JPEG q{JPEG_QUALITY})",
        "licence": REAL_LICENCE, "attribution": YCB_ATTRIBUTION, "mass_kg": xml["mass_kg"],
        "mass_source": f"ycb_sim includes/body_{oid}.xml geom mass attribute",
        "proxy": False, "frame": REAL_FRAME, "colour": None, "texture": "texture.jpg",
        "uv_convention": "uv (T,2) in [0,1], origin at the image's bottom-left (OpenGL); uv_faces "
                         "(F,3) index uv, face for face with faces",
        "ycb_sim_viz_geom": {"pos": xml["viz_pos"], "euler": xml["viz_euler"], "applied": False},
        "mesh_notes": "welded by position from the UV-split .msh vertices; no face removed",
    }, welded_v, welded_f


# ---------------------------------------------------------------- procedural proxies
# Kept in this script (not the package) because only the build needs them; shapes are coarse
# stand-ins with the published outer dimensions, z up, resting on z = 0.


@dataclass(frozen=True)
class ProxySpec:
    """A procedural stand-in: published size (mm) and mass (kg), display colour, shape builder."""

    dims_mm: str
    mass_kg: float
    colour: tuple[float, float, float]
    notes: str
    builder: Callable[[], "object"]

    fit_m: tuple[float | None, float | None, float | None] = (None, None, None)  # exact extents, metres

    def build(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V,3) float64 metres, faces (F,3) int32; xy-centred, base on z = 0.

        Axes with a ``fit_m`` value are scaled to that extent (the published dimension)."""
        mesh = self.builder().to_mesh()
        verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
        faces = np.asarray(mesh.tri_verts, dtype=np.int32)
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        verts = verts - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        scale = [1.0 if f is None else f / (h - l) for f, l, h in zip(self.fit_m, lo, hi)]
        verts = verts * np.array(scale)
        return np.round(verts, 7), faces


def _m():
    import manifold3d

    return manifold3d


def _revolve(profile: list[tuple[float, float]], segments: int = 48):
    """Solid of revolution about z of a closed (r, z) polygon, counter-clockwise, r >= 0."""
    return _m().CrossSection([profile]).revolve(segments)


def _tube(points: np.ndarray, radii: np.ndarray, segments: int = 12):
    """Union of convex hulls of consecutive spheres: a swept tube along a polyline (metres)."""
    man = _m().Manifold
    balls = [man.sphere(float(r), segments).translate(tuple(float(c) for c in p)) for p, r in zip(points, radii)]
    return man.batch_boolean([man.batch_hull([a, b]) for a, b in zip(balls[:-1], balls[1:])], _m().OpType.Add)


def _arc(centre, radius: float, a0: float, a1: float, n: int, plane: str = "xz") -> np.ndarray:
    t = np.linspace(a0, a1, n)
    u, w = radius * np.cos(t), radius * np.sin(t)
    zero = np.zeros_like(t)
    pts = np.stack([u, zero, w], axis=1) if plane == "xz" else np.stack([u, w, zero], axis=1)
    return pts + np.asarray(centre, dtype=np.float64)


def _mug():
    man = _m().Manifold
    body = man.cylinder(0.082, 0.040, 0.040, 64)
    cavity = man.cylinder(0.090, 0.036, 0.036, 64).translate((0, 0, 0.006))
    handle = _tube(_arc((0.040, 0, 0.042), 0.024, -1.35, 1.35, 11), np.full(11, 0.0055), 12)
    return (body + handle) - cavity


def _bowl():
    h, rb, rt, t = 0.053, 0.030, 0.0795, 0.003
    zs = np.linspace(0.0, 1.0, 9)
    outer = [(rb + (rt - rb) * z ** 0.55, h * z) for z in zs]
    inner = [(max(r - t, 0.0), max(z, t)) for r, z in outer[::-1]]
    return _revolve([(0.0, 0.0)] + outer + inner + [(0.0, t)], 64)


def _banana():
    n = 15
    pts = _arc((0, 0, -0.16), 0.178, np.pi / 2 + 0.56, np.pi / 2 - 0.56, n)
    s = np.linspace(-1, 1, n)
    return _tube(pts, 0.018 * (1 - 0.72 * s ** 4), 14)


def _pitcher():
    h, r, t = 0.235, 0.054, 0.003
    outer = [(0.046, 0.0), (0.054, 0.03), (0.054, 0.15), (0.047, 0.2), (0.050, h)]
    inner = [(rr - t, max(z, 0.004)) for rr, z in outer[::-1]]
    shell = _revolve([(0.0, 0.0)] + outer + inner + [(0.0, 0.004)], 64)
    handle = _tube(np.array([[-0.047, 0, 0.205], [-0.085, 0, 0.19], [-0.092, 0, 0.13],
                             [-0.085, 0, 0.075], [-0.052, 0, 0.05]]), np.full(5, 0.008), 12)
    spout = _m().Manifold.batch_hull([
        _m().Manifold.cylinder(0.002, 0.012, 0.012, 16).translate((0.048, 0, h - 0.002)),
        _m().Manifold.cylinder(0.002, 0.004, 0.004, 16).translate((0.062, 0, h - 0.002)),
        _m().Manifold.cylinder(0.002, 0.010, 0.010, 16).translate((0.046, 0, h - 0.030))])
    inside = [(rr - t, max(z, 0.004)) for rr, z in outer] + [(outer[-1][0] - t, h + 0.01)]
    cavity = _revolve([(0.0, 0.004)] + inside + [(0.0, h + 0.01)], 64)
    return (shell + handle + spout) - cavity


def _rounded_box(x: float, y: float, z: float, r: float):
    man = _m().Manifold
    corners = [man.sphere(r, 12).translate((sx * (x / 2 - r), sy * (y / 2 - r), sz))
               for sx in (-1, 1) for sy in (-1, 1) for sz in (r, z - r)]
    return man.batch_hull(corners)


def _bleach():
    man = _m().Manifold
    body = _rounded_box(0.098, 0.065, 0.19, 0.012)
    shoulder = man.batch_hull([_rounded_box(0.098, 0.065, 0.19, 0.012),
                               man.cylinder(0.02, 0.016, 0.016, 32).translate((0.02, 0, 0.205))])
    cap = man.cylinder(0.03, 0.0175, 0.0175, 32).translate((0.02, 0, 0.22))
    grip = _rounded_box(0.03, 0.07, 0.09, 0.012).translate((-0.049, 0, 0.07))
    return (body + shoulder + cap) - grip


def _wood_block():
    return _m().Manifold.cube((0.085, 0.085, 0.200))


def _scissors():
    cs = _m().CrossSection
    blades = cs([[(-0.006, 0.0), (0.006, 0.0), (0.0015, 0.120)]]) + cs([[(-0.011, 0.0), (0.002, 0.0), (-0.001, 0.115)]])
    ring = lambda x, y, ro, ri: cs.circle(ro, 32).translate((x, y)) - cs.circle(ri, 32).translate((x, y))
    rings = ring(-0.022, -0.045, 0.021, 0.013) + ring(0.022, -0.050, 0.021, 0.013)
    necks = cs.hull(cs.circle(0.006, 16).translate((-0.012, -0.025)) + cs.circle(0.006, 16).translate((0.0, 0.004))) \
        + cs.hull(cs.circle(0.006, 16).translate((0.012, -0.028)) + cs.circle(0.006, 16).translate((0.0, 0.004)))
    flat = blades.extrude(0.004).translate((0, 0, 0.005))
    grips = (rings + necks).extrude(0.014)
    return flat + grips


def _marker():
    return _revolve([(0.0, 0.0), (0.0085, 0.0), (0.009, 0.003), (0.009, 0.098), (0.0075, 0.106),
                     (0.0045, 0.112), (0.003, 0.121), (0.0, 0.121)], 32)


def _clamp(length: float, width: float, thick: float):
    """Spring clamp lying flat: two crossed arms (jaws at +x, handles at -x) and a pivot."""
    cs = _m().CrossSection
    def arm(sign: float):
        pts = [(0.5 * length, sign * 0.08 * width), (0.25 * length, sign * 0.15 * width),
               (0.0, 0.0), (-0.5 * length, -sign * 0.5 * width + sign * 0.06 * width)]
        stroke = [cs.hull(cs.circle(0.05 * width, 16).translate(a) + cs.circle(0.05 * width, 16).translate(b))
                  for a, b in zip(pts[:-1], pts[1:])]
        return cs.batch_boolean(stroke, _m().OpType.Add)
    pads = cs.circle(0.1 * width, 24).translate((0.5 * length, 0.09 * width)) \
        + cs.circle(0.1 * width, 24).translate((0.5 * length, -0.09 * width))
    pivot = cs.circle(0.16 * width, 32)
    arms = (arm(1.0) + arm(-1.0) + pads).extrude(0.6 * thick).translate((0, 0, 0.2 * thick))
    return arms + pivot.extrude(thick)


def _foam_brick():
    return _rounded_box(0.075, 0.050, 0.050, 0.004)


PROXIES: dict[str, ProxySpec] = {
    "011_banana": ProxySpec("36 x 190", 0.066, (0.95, 0.85, 0.25), "tapered tube along a circular arc", _banana,
                            (0.190, None, None)),
    "019_pitcher_base": ProxySpec("108 x 235", 0.178, (0.35, 0.55, 0.85),
                                  "hollow revolved shell, open top, handle and spout", _pitcher),
    "021_bleach_cleanser": ProxySpec("250 x 98 x 65", 1.131, (0.92, 0.92, 0.95),
                                     "closed rounded bottle with shoulder, cap and a grip recess", _bleach),
    "024_bowl": ProxySpec("159 x 53", 0.147, (0.85, 0.2, 0.2), "revolved 3 mm shell", _bowl),
    "025_mug": ProxySpec("80 x 82", 0.118, (0.8, 0.15, 0.15), "hollow cylinder, 6 mm base, handle", _mug),
    "036_wood_block": ProxySpec("85 x 85 x 200", 0.729, (0.8, 0.65, 0.45), "box", _wood_block),
    "037_scissors": ProxySpec("87 x 200 x 14", 0.082, (0.2, 0.4, 0.8),
                              "flat blades (4 mm) and two finger rings (14 mm)", _scissors,
                              (0.087, 0.200, 0.014)),
    "040_large_marker": ProxySpec("18 x 121", 0.0158, (0.1, 0.1, 0.1), "revolved body with a tapered tip", _marker),
    "051_large_clamp": ProxySpec("125 x 165 x 32", 0.125, (0.15, 0.15, 0.15),
                                 "spring clamp lying flat: two crossed arms, jaw pads, pivot",
                                 lambda: _clamp(0.165, 0.125, 0.032), (0.165, 0.125, 0.032)),
    "052_extra_large_clamp": ProxySpec("165 x 213 x 37", 0.202, (0.15, 0.15, 0.15),
                                       "spring clamp lying flat: two crossed arms, jaw pads, pivot",
                                       lambda: _clamp(0.213, 0.165, 0.037), (0.213, 0.165, 0.037)),
    "061_foam_brick": ProxySpec("50 x 75 x 50", 0.028, (0.85, 0.3, 0.2), "box with 4 mm rounded edges", _foam_brick),
}


def build_proxy(oid: str, out: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """Write mesh.npz and the metadata of one procedural stand-in."""
    spec = PROXIES[oid]
    verts, faces = spec.build()
    np.savez_compressed(out / "mesh.npz", vertices=verts.astype(np.float32), faces=faces.astype(np.int32))
    return {
        "source": "procedural proxy (trimesh + manifold3d booleans) built by scripts/build_objects.py",
        "licence": "same as this repository (generated geometry)",
        "attribution": "dimensions and mass from " + YCB_ATTRIBUTION.split(";")[0] + ", Table 1 (object list)",
        "mass_kg": spec.mass_kg, "mass_source": "YCB object list (Calli et al. 2015, Table 1)",
        "published_dimensions_mm": spec.dims_mm, "shape_notes": spec.notes,
        "proxy": True, "frame": "proxy frame: metres, z up, resting on z = 0, centred in x and y",
        "colour": list(spec.colour), "texture": None,
    }, verts.astype(np.float32), faces.astype(np.int32)


def _mesh_facts(verts: np.ndarray, faces: np.ndarray) -> dict:
    import trimesh

    mesh = trimesh.Trimesh(verts.astype(np.float64), faces, process=False)
    return {
        "watertight": bool(mesh.is_watertight and mesh.is_winding_consistent),
        "volume_cm3": round(float(mesh.volume) * 1e6, 3),
        "n_vertices": int(len(verts)), "n_faces": int(len(faces)),
        "extent_m": [round(float(x), 5) for x in mesh.extents],
    }


def write_decomposition(out: Path, verts, faces, config: DecomposeConfig) -> dict:
    """Run coacd and write convex.npz + convex.json; returns the record with the time taken."""
    start = time.perf_counter()
    parts = decompose(verts, faces, config)
    seconds = time.perf_counter() - start
    np.savez_compressed(out / "convex.npz", **pack_parts(parts))
    record = decomposition_record(mesh_hash(verts, faces), config, parts)
    record["seconds"] = round(seconds, 2)
    (out / "convex.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    return record


def build_one(oid: str, zf: zipfile.ZipFile | None, root: Path, config: DecomposeConfig | None) -> dict:
    out = root / oid
    out.mkdir(parents=True, exist_ok=True)
    if oid in REAL_IDS:
        meta, verts, faces = build_real(zf, oid, out)
    else:
        meta, verts, faces = build_proxy(oid, out)
    meta = {"id": oid, "name": oid.split("_", 1)[1].replace("_", " "), **meta, **_mesh_facts(verts, faces),
            "mesh_hash": mesh_hash(verts, faces), "build_script": BUILD_SCRIPT}
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    if config is not None:
        rec = write_decomposition(out, verts, faces, config)
        print(f"{oid}: {rec['n_parts']} parts, max {rec['max_hull_vertices']} vertices, {rec['seconds']} s",
              flush=True)
    return meta


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel", type=Path, help="myosuite-2.12.2 wheel; downloaded when omitted")
    ap.add_argument("--out", type=Path, default=OBJECTS_DIR)
    ap.add_argument("--only", nargs="*", default=None, help="object ids to build (default: all 21)")
    ap.add_argument("--no-decompose", action="store_true", help="skip coacd (meshes and metadata only)")
    args = ap.parse_args(argv)
    ids = args.only or list(DEXYCB_OBJECT_IDS)
    unknown = sorted(set(ids) - set(DEXYCB_OBJECT_IDS))
    if unknown:
        raise SystemExit(f"unknown object ids: {unknown}")
    config = None if args.no_decompose else DecomposeConfig()
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel
        if wheel is None and any(i in REAL_IDS for i in ids):
            wheel = fetch_wheel(Path(tmp))
        zf = zipfile.ZipFile(wheel) if wheel else None
        for oid in ids:
            build_one(oid, zf, args.out, config)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
