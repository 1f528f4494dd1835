"""Compare graspeval's penetration modes with the published functions, sample by sample.

The published code is not part of this repository: fetch GraspTTA (hwjiang1510/GraspTTA) and CPF
(lixiny/CPF) yourself and pass their folders. This script imports their modules from those folders
(torch required; CPF's Cython ``triangle_hash`` built in place for ``--cpf-solid``) and calls:
GraspTTA ``metric.penetration.load_batch_info`` and ``metric.intersect.get_sample_intersect_volume``;
CPF ``hocontact.utils.collisionutils.penetration_loss_hand_in_obj`` (square root, as its
``scripts/fit_geo.py`` reports it) and ``solid_intersection_volume``. Their ray test keeps every
(point, triangle) pair in memory, so it is called on chunks of hand vertices (each point's answer
is independent of the others). Environment shims only: ``joblib`` and ``liegroups`` stand-ins (not
used by the functions called) and ``np.bool`` for numpy 2.

    .venv/bin/python scripts/compare_published.py --grasptta GRASPTTA_DIR --cpf CPF_DIR \
        --pred assets/demo/pred_medium.npz --out published.json [--cpf-solid] [--markdown table.md]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import types
from pathlib import Path

import numpy as np

CHUNK = 128  # hand vertices per call of the published ray test
CAPTURED: dict = {}  # the published ray test's last answer (exterior), per repository


def _load_published(grasptta: Path, cpf: Path):
    import torch

    sys.modules.setdefault("joblib", types.SimpleNamespace(Parallel=None, delayed=None))
    sys.modules.setdefault("liegroups", types.SimpleNamespace(SO3=None))
    if not hasattr(np, "bool"):
        np.bool = bool  # CPF's inside_mesh.py uses the alias numpy 2 removed
    sys.path.insert(0, str(grasptta))
    import metric.contactutils as g_contact
    import metric.intersect as g_intersect
    import metric.penetration as g_penetration

    for name in ("hocontact", "hocontact.utils"):  # skip the package __init__ files (training imports)
        pkg = types.ModuleType(name)
        pkg.__path__ = [str(cpf / name.replace(".", "/"))]
        sys.modules[name] = pkg
    sys.path.insert(0, str(cpf))
    import hocontact.utils.collisionutils as c_collision

    def chunked(original, name):
        def run(ray_origins, obj_triangles, *args, **kwargs):
            parts = [original(ray_origins[:, s : s + CHUNK], obj_triangles, *args, **kwargs)
                     for s in range(0, ray_origins.shape[1], CHUNK)]
            CAPTURED[name] = torch.cat(parts, dim=1)
            return CAPTURED[name]
        return run

    g_contact.batch_mesh_contains_points = chunked(g_contact.batch_mesh_contains_points, "grasptta")
    c_collision.batch_mesh_contains_points = chunked(c_collision.batch_mesh_contains_points, "cpf")
    return g_contact, g_penetration, g_intersect, c_collision


def _published(mods, hand, open_faces, closed_faces, obj_cam, obj_faces, vox, pose, cpf_solid: bool) -> dict:
    import torch

    g_contact, g_penetration, g_intersect, c_collision = mods
    info = {"hand_verts": hand, "hand_faces": open_faces, "obj_verts": obj_cam, "obj_faces": obj_faces}
    out = {"grasptta_pd_m": float(g_penetration.load_batch_info(info)),
           "inside": (~CAPTURED["grasptta"][0]).numpy(),
           "grasptta_siv_m3": float(g_intersect.get_sample_intersect_volume(info)),
           "cpf_pd_m": float(torch.sqrt(c_collision.penetration_loss_hand_in_obj(
               torch.from_numpy(hand).float(), torch.from_numpy(obj_cam).float(),
               torch.from_numpy(obj_faces).long())).reshape(-1)[0])}
    out["cpf_inside_same"] = bool(((~CAPTURED["cpf"][0]).numpy() == out["inside"]).all())
    if cpf_solid:
        volume, _, _ = c_collision.solid_intersection_volume(hand, closed_faces, vox.points, pose[:3, 3],
                                                             pose[:3, :3], vox.volume)
        out["cpf_solid_m3"] = float(volume)
    return out


def _ours(hand, open_faces, closed_faces, geom, pose) -> dict:
    from graspeval.metrics.penetration import PenetrationConfig, hand_object_metrics, penetration_depth_details

    gt = hand_object_metrics(hand, closed_faces, geom, PenetrationConfig("grasptta", "legacy-surface"), pose,
                             open_faces)
    cpf = penetration_depth_details(hand, geom, "cpf", pose)
    return {"inside": gt.inside_vertices, "grasptta_pd_m": gt.pd_m, "grasptta_siv_m3": gt.siv_m3,
            "cpf_pd_m": cpf.pd_m, "cpf_solid_m3": gt.artefact["siv_solid_m3"],
            "pd_exact_test_m": gt.artefact["pd_exact_test_m"], "skipped_share": gt.artefact["cutoff_skipped_share"],
            "n_unconfirmed": gt.artefact["n_inside_unconfirmed"]}


def _reused(row: dict, n_verts: int) -> dict:
    """A published row from an earlier output (its inside vertices as indices, where it has them)."""
    out = {k: row[k] for k in ("grasptta_pd_m", "grasptta_siv_m3", "cpf_pd_m", "cpf_solid_m3", "cpf_inside_same")
           if k in row}
    if "inside_ids" in row:
        out["inside"] = np.zeros(n_verts, dtype=bool)
        out["inside"][row["inside_ids"]] = True
    return out


class _Voxels:
    """CPF's solid-volume inputs from graspeval's 80^3 solid voxels: occupied centres (model frame)
    and the voxel volume."""

    def __init__(self, geom, resolution: int = 80):
        vox = geom.solid_voxels(resolution)
        ijk = np.argwhere(vox.occupied)
        self.points = vox.origin + (ijk + 0.5) * vox.pitch
        self.volume = vox.voxel_volume_m3


def _agreement(ref: np.ndarray, ours: np.ndarray, factor: float) -> dict:
    close = np.abs(ref - ours) <= 1e-3 * np.maximum(np.abs(ref), np.abs(ours))
    r = float(np.corrcoef(ref, ours)[0, 1]) if ref.std() > 0 and ours.std() > 0 else None
    return {"ref_mean": float(ref.mean() * factor), "ours_mean": float(ours.mean() * factor), "pearson_r": r,
            "within_1e-3_rel": float(close.mean()), "n": int(len(ref)),
            "differ": [int(i) for i in np.flatnonzero(~close)]}


_ROWS = (("grasptta_pd_m", "GraspTTA `load_batch_info` PD vs `--pd-mode grasptta`"),
         ("cpf_pd_m", "CPF `penetration_loss_hand_in_obj` PD (sqrt) vs `--pd-mode cpf`"),
         ("grasptta_siv_m3", "GraspTTA `get_sample_intersect_volume` vs `--siv-mode legacy-surface`"),
         ("cpf_solid_m3", "CPF `solid_intersection_volume` vs default `solid` (same 80^3 voxels)"))


def markdown(doc: dict) -> str:
    """The comparison table (one row per published function) and the artefact lines, in Markdown."""
    s = doc["summary"]
    lines = ["| published function vs graspeval mode | ref mean | graspeval mean | Pearson r | samples within 1e-3 "
             "relative | samples that differ |", "|---|---|---|---|---|---|"]
    for key, label in _ROWS:
        if key not in s:
            continue
        row = s[key]
        r = "-" if row["pearson_r"] is None else f"{row['pearson_r']:.7f}"
        n_close = round(row["within_1e-3_rel"] * row["n"])
        lines.append(f"| {label} | {row['ref_mean']:.3f} {row['unit']} | {row['ours_mean']:.3f} {row['unit']} | {r} "
                     f"| {n_close}/{row['n']} ({100 * row['within_1e-3_rel']:.1f} %) | {', '.join(row['differ']) or '-'} |")
    iv, art = s["inside_vertices"], s["artefact"]
    lines.append("")
    if iv["samples_compared"]:
        lines += [f"Inside vertices (published ray test vs `reference_ray_contains`): {iv['vertices_differing']} "
                  f"of {iv['vertices']} hand vertices differ, on {iv['samples_with_any_difference']} of "
                  f"{iv['samples_compared']} samples."]
    lines += [f"CPF's copy of the ray test equals GraspTTA's on {iv['cpf_ray_test_equals_grasptta_on_samples']} of "
              f"{doc['n']} samples.",
              f"Artefact on these samples: the |det| cutoff skips {100 * art['skipped_share_mean']:.1f} % of the "
              f"object triangles on average (at most {100 * art['skipped_share_max']:.1f} %); "
              f"{len(art['samples_unconfirmed'])} samples have inside vertices the exact test does not confirm; "
              f"GraspTTA PD {s['grasptta_pd_m']['ours_mean']:.2f} mm, {art['pd_exact_test_mm']:.2f} mm with the exact "
              f"inside test (same distance function)."]
    return "\n".join(lines) + "\n"


def _summarise(ids: list[str], ref_rows: list[dict], our_rows: list[dict], cpf_solid: bool) -> dict:
    """Agreement per published function, inside-vertex agreement and the artefact on these samples."""
    keys = [("grasptta_pd_m", 1000.0, "mm"), ("cpf_pd_m", 1000.0, "mm"), ("grasptta_siv_m3", 1e6, "cm^3")]
    if cpf_solid:
        keys.append(("cpf_solid_m3", 1e6, "cm^3"))
    summary = {}
    for key, factor, unit in keys:
        ref = np.array([r[key] for r in ref_rows])
        ours = np.array([o[key] for o in our_rows])
        summary[key] = _agreement(ref, ours, factor) | {"unit": unit}
        summary[key]["differ"] = [ids[k] for k in summary[key]["differ"]]
    have = [(r, o) for r, o in zip(ref_rows, our_rows) if "inside" in r]
    inside_diff = [int((r["inside"] != o["inside"]).sum()) for r, o in have]
    summary["inside_vertices"] = {"samples_compared": len(have),
                                  "samples_with_any_difference": int(sum(d > 0 for d in inside_diff)),
                                  "vertices_differing": int(sum(inside_diff)),
                                  "vertices": int(sum(len(r["inside"]) for r, _ in have)),
                                  "cpf_ray_test_equals_grasptta_on_samples": int(sum(r["cpf_inside_same"]
                                                                                     for r in ref_rows))}
    summary["artefact"] = {
        "skipped_share_mean": float(np.mean([o["skipped_share"] for o in our_rows])),
        "skipped_share_max": float(np.max([o["skipped_share"] for o in our_rows])),
        "samples_unconfirmed": [s for s, o in zip(ids, our_rows) if o["n_unconfirmed"] > 0],
        "pd_exact_test_mm": float(np.mean([o["pd_exact_test_m"] for o in our_rows]) * 1000)}
    return summary


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasptta", type=Path, required=True)
    ap.add_argument("--cpf", type=Path, required=True)
    ap.add_argument("--pred", type=Path, default=Path("assets/demo/pred_medium.npz"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--limit", type=int, default=0, help="first N samples only (0: all)")
    ap.add_argument("--cpf-solid", action="store_true", help="also CPF's solid_intersection_volume")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    ap.add_argument("--reference-from", type=Path, default=None,
                    help="reuse the published functions' values from an earlier --out of this script (same --pred) "
                         "and recompute graspeval's only")
    args = ap.parse_args(argv)

    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.geometry.voxel import pose_points
    from graspeval.metrics.penetration import ObjectGeometry

    reused = None
    if args.reference_from is not None:
        reused = {r["sample_id"]: r for r in json.loads(args.reference_from.read_text())["per_sample"]}
    mods = None if reused else _load_published(args.grasptta.resolve(), args.cpf.resolve())
    data = np.load(args.pred, allow_pickle=False)
    topo = load_topology(str(data["hand_model"]))
    lib, geoms, voxels = ObjectLibrary(None), {}, {}
    n = len(data["sample_id"]) if args.limit <= 0 else min(args.limit, len(data["sample_id"]))
    ref_rows, our_rows, ids, t0 = [], [], [], time.time()
    for i in range(n):
        oid = str(data["object_id"][i])
        if oid not in geoms:
            model = lib.get(oid)
            geoms[oid] = ObjectGeometry(model.vertices, model.faces)
            voxels[oid] = _Voxels(geoms[oid])
        geom, pose = geoms[oid], data["object_pose"][i].astype(np.float64)
        hand = data["hand_verts"][i].astype(np.float64)
        obj_cam = pose_points(geom.vertices, pose)
        if reused is None:
            ref_rows.append(_published(mods, hand, topo.faces, topo.faces_closed, obj_cam, geom.faces, voxels[oid],
                                       pose, args.cpf_solid))
        else:
            ref_rows.append(_reused(reused[str(data["sample_id"][i])], len(hand)))
        our_rows.append(_ours(hand, topo.faces, topo.faces_closed, geom, pose))
        ids.append(str(data["sample_id"][i]))
        print(f"{i + 1}/{n} {ids[-1]} {oid} {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    summary = _summarise(ids, ref_rows, our_rows, args.cpf_solid)
    per_sample = [{"sample_id": s, **{k: r[k] for k in r if k != "inside"},
                   **({"inside_ids": np.flatnonzero(r["inside"]).tolist()} if "inside" in r else {}),
                   **{f"ours_{k}": o[k] for k in o if k != "inside"}} for s, r, o in zip(ids, ref_rows, our_rows)]
    doc = {"pred": str(args.pred), "n": n, "seconds": time.time() - t0,
           "reference_from": None if args.reference_from is None else str(args.reference_from),
           "summary": summary, "per_sample": per_sample}
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    if args.markdown is not None:
        args.markdown.write_text(markdown(doc))
    print(markdown(doc))


if __name__ == "__main__":
    main()
