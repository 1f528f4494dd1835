"""Ferrari-Canny Q1: graspeval's q1 beside Dex-Net's own ``PointGraspMetrics3D.ferrari_canny_L1``, sample by sample.

Dex-Net is not part of this repository: fetch BerkeleyAutomation/dex-net yourself and pass its folder (the one
holding ``src/dexnet/grasping``). Needs ``cvxopt`` and ``pyhull`` (PyPI), which Dex-Net's quality.py imports;
neither is a dependency of graspeval. This script loads Dex-Net's ``grasping/quality.py`` and
``grasping/grasp_quality_config.py`` from that folder as they are and calls, unchanged,
``PointGraspMetrics3D.ferrari_canny_L1`` (which calls its ``grasp_matrix`` and ``min_norm_vector_in_facet``)
with a ``QuasiStaticGraspQualityConfig``. Environment shims only: stand-ins for the imports the called
functions do not use (``dexnet.grasping``'s package classes, ``meshpy``, ``IPython``), ``iteritems`` for the
config's Python 2 dict loop, and pyhull's input handed as Python floats (pyhull writes points with ``repr``,
which numpy 2 turns into ``np.float64(...)``; a Python float's repr is exact).

Both sides get the same contacts: graspeval's ``grasp_contacts`` and ``friction_cone_wrenches`` exactly as
``evaluate --q1`` calls them (hand labels of the file's hand model, centre of mass = mean object vertex,
radius = largest vertex distance from it). Dex-Net gets the cone-edge forces (3 x 8C), their torques about the
centre of mass unscaled (3 x 8C), the inward normals (3 x C, only read for soft fingers, off), and
``torque_scaling = 1 / radius``, graspeval's convention (Dex-Net's own default when the key is absent is
1 / median of the mesh bounding box's max corner). A sample without contacts is 0 on both sides (Dex-Net's
``grasp_quality`` returns 0 before the metric when it has no normals). The same comparison is run on the
analytic wrench sets of tests/graspeval/test_grasp_quality.py.

    PYTHONPATH=. .venv/bin/python scripts/q1_dexnet_study.py --dexnet DEXNET_DIR [--n N] [--json out.json] \
        [--write-report]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "assets" / "demo"
FILES = ("gt", "pred_small", "pred_medium", "pred_large")
SECTION = "Q1 against Dex-Net's ferrari_canny_L1"
ABS_TOL, REL_TOL = 1e-3, 1e-6


class _Py2Dict(dict):
    def iteritems(self):  # GraspQualityConfig.__init__ loops with Python 2's iteritems
        return iter(self.items())


def load_dexnet(dexnet: Path):
    """Dex-Net's PointGraspMetrics3D and QuasiStaticGraspQualityConfig, from ``dexnet``/src/dexnet/grasping."""
    import pyhull.convex_hull

    grasping = dexnet / "src" / "dexnet" / "grasping"
    if not (grasping / "quality.py").is_file():
        raise SystemExit(f"--dexnet: {grasping / 'quality.py'} not found")
    pkg = types.ModuleType("dexnet.grasping")  # the package __init__ imports meshes, SDFs, grippers: not used here
    pkg.__path__ = [str(grasping)]
    pkg.PointGrasp = pkg.GraspableObject3D = pkg.GraspQualityConfig = type("Unused", (), {})
    sys.modules.setdefault("dexnet", types.ModuleType("dexnet")).__path__ = [str(grasping.parent)]
    sys.modules["dexnet.grasping"] = pkg
    for top, subs in (("meshpy", ("obj_file", "sdf_file")), ("IPython", ())):
        if top not in sys.modules and importlib.util.find_spec(top) is None:
            for name in (top, *(f"{top}.{sub}" for sub in subs)):
                sys.modules[name] = types.ModuleType(name)
            for sub in subs:
                setattr(sys.modules[top], sub, sys.modules[f"{top}.{sub}"])
    mods = {}
    for name in ("grasp_quality_config", "quality"):
        spec = importlib.util.spec_from_file_location(f"dexnet.grasping.{name}", grasping / f"{name}.py")
        mods[name] = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mods[name]
        spec.loader.exec_module(mods[name])
    real = pyhull.convex_hull.ConvexHull
    mods["quality"].cvh = types.SimpleNamespace(ConvexHull=lambda points, **kw: real(np.asarray(points).tolist(), **kw))
    return mods["quality"].PointGraspMetrics3D, mods["grasp_quality_config"].QuasiStaticGraspQualityConfig


def _config(config_cls, torque_scaling: float, mu: float, n_edges: int):
    return config_cls(_Py2Dict(quality_method="ferrari_canny_L1", friction_coef=mu, num_cone_faces=n_edges,
                               soft_fingers=False, quality_type="quasi_static", check_approach=False,
                               all_contacts_required=True, torque_scaling=torque_scaling))


def _dexnet_q1(metrics, config, forces, torques, normals) -> tuple[float, float]:
    """(Dex-Net's Q1, its first QP's min norm of the whole hull, for the diagnosis)."""
    q = metrics.ferrari_canny_L1(forces, torques, normals, soft_fingers=False, params=config)
    g = metrics.grasp_matrix(forces, torques, normals, False, params=config)
    whole, _ = metrics.min_norm_vector_in_facet(g)
    return float(q), float(whole)


def analytic_cases(metrics, config_cls) -> list[dict]:
    """The wrench sets of tests/graspeval/test_grasp_quality.py (torque scaling 1: already wrenches)."""
    from graspeval.metrics.grasp_quality import friction_cone_wrenches, q1_from_wrenches

    cube = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6)).reshape(6, -1).T
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    angles = 2 * np.pi * np.arange(3) / 3
    rim = np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)

    def sphere(points, mu=0.5):
        return friction_cone_wrenches(points, points / np.linalg.norm(points, axis=1, keepdims=True), np.zeros(3),
                                      0.03, mu, 8)

    cases = [("cross-polytope (1/sqrt 6)", np.concatenate([np.eye(6), -np.eye(6)])),
             ("cube (1)", cube), ("cube x 0.25", 0.25 * cube), ("cube + 1.5 (origin outside)", cube + 1.5),
             ("cube + 1 (origin on a facet)", cube + 1.0),
             ("sphere, 6 axis contacts", sphere(0.03 * axes)),
             ("sphere, 6 axis contacts, mu 1", sphere(0.03 * axes, 1.0)),
             ("disc rim, 3 contacts", sphere(0.03 * rim)),
             ("sphere, 2 antipodal contacts", sphere(0.03 * axes[[0, 3]])),
             ("sphere, 5 one-sided contacts", sphere(0.03 * np.array(
                 [[1.0, 0, 0], [0.8, 0.6, 0], [0.8, 0, 0.6], [0.8, -0.6, 0], [0.8, 0, -0.6]])))]
    out = []
    for name, w in cases:
        ours = q1_from_wrenches(w)
        try:
            theirs, whole = _dexnet_q1(metrics, _config(config_cls, 1.0, 0.5, 8), w[:, :3].T, w[:, 3:].T,
                                       np.zeros((3, 0)))
        except Exception as exc:  # noqa: BLE001 - Dex-Net's own failure is a result here
            theirs, whole = float("nan"), float("nan")
            name += f" (Dex-Net raised {type(exc).__name__})"
        out.append({"case": name, "ours": ours, "dexnet": theirs, "dexnet_whole_min_norm": whole})
    return out


def demo_file(metrics, config_cls, name: str, n: int | None) -> list[dict]:
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.metrics.grasp_quality import Q1_CONTACT_M, friction_cone_wrenches, grasp_contacts, q1_from_wrenches
    from graspeval.metrics.penetration import ObjectGeometry
    from graspeval.runner.grasp_jobs import GraspSpec, grasp_metrics
    from graspeval.runner.grasp_options import grasp_spec
    from graspeval.runner.jobs import SampleJob

    data = np.load(DEMO / f"{name}.npz")
    spec = grasp_spec(("q1",), str(data["hand_model"]), None, False)
    spec = GraspSpec(extras=("q1",), hand_labels=spec.hand_labels)  # Q1 alone (no graspit measure)
    lib, geoms = ObjectLibrary(), {}
    rows = []
    for i in range(len(data["sample_id"]) if n is None else min(n, len(data["sample_id"]))):
        oid = str(data["object_id"][i])
        if oid not in geoms:
            model = lib.get(oid)
            geoms[oid] = ObjectGeometry(model.vertices, model.faces)
        geom = geoms[oid]
        pose = data["object_pose"][i].astype(np.float64)
        job = SampleJob(i, str(data["sample_id"][i]), oid, data["hand_verts"][i].astype(np.float64), pose)
        evaluate_q1 = grasp_metrics(spec, job, geom, np.zeros((0, 3), np.int64))["q1"]  # what evaluate --q1 writes
        hand = (job.hand_verts - pose[:3, 3]) @ pose[:3, :3]
        com = geom.vertices.mean(axis=0)
        radius = float(np.linalg.norm(geom.vertices - com, axis=1).max())
        contacts = grasp_contacts(hand, spec.hand_labels, geom.surface, geom.inside(hand), Q1_CONTACT_M)
        row = {"sample": str(data["sample_id"][i]), "object": oid, "contacts": len(contacts.points),
               "ours": float(evaluate_q1), "dexnet": 0.0, "dexnet_whole_min_norm": None, "dexnet_s": 0.0}
        if len(contacts.points):
            w = friction_cone_wrenches(contacts.points, contacts.normals, com, radius, spec.mu, spec.n_edges)
            if q1_from_wrenches(w) != evaluate_q1:
                raise AssertionError(f"{name} {i}: the rebuilt wrenches do not give evaluate's q1")
            unscaled = friction_cone_wrenches(contacts.points, contacts.normals, com, 1.0, spec.mu, spec.n_edges)
            start = time.perf_counter()
            try:
                row["dexnet"], row["dexnet_whole_min_norm"] = _dexnet_q1(
                    metrics, _config(config_cls, 1.0 / radius, spec.mu, spec.n_edges), unscaled[:, :3].T,
                    unscaled[:, 3:].T, -contacts.normals.T)
            except Exception as exc:  # noqa: BLE001
                row["dexnet"], row["dexnet_error"] = float("nan"), f"{type(exc).__name__}: {exc}"
            row["dexnet_s"] = time.perf_counter() - start
            row["_inputs"] = (unscaled, -contacts.normals.T, radius)
        rows.append(row)
    return rows


def diagnose(metrics, config_cls, rows: dict[str, list[dict]]) -> list[dict]:
    """Every sample whose two values differ by more than 1e-6 relative, again: Dex-Net under tight cvxopt
    tolerances (abstol = reltol = feastol = 1e-12; a solver setting, their code unchanged), the count of weights
    > 1e-4 in its whole-hull QP (its interior test), and the origin's side of our hull (the largest facet offset
    of scipy's qhull: > 0, the origin lies outside, at least that far)."""
    import cvxopt
    from scipy.spatial import ConvexHull

    out = []
    for name, file_rows in rows.items():
        for r in file_rows:
            if "_inputs" not in r or _rel(r["ours"], r["dexnet"]) <= REL_TOL:
                continue
            w, normals, radius = r["_inputs"]
            config = _config(config_cls, 1.0 / radius, 0.5, 8)
            g = metrics.grasp_matrix(w[:, :3].T, w[:, 3:].T, normals, False, params=config)
            _, v = metrics.min_norm_vector_in_facet(g)
            saved = dict(cvxopt.solvers.options)
            cvxopt.solvers.options.update(abstol=1e-12, reltol=1e-12, feastol=1e-12)
            try:
                tight, tight_whole = _dexnet_q1(metrics, config, w[:, :3].T, w[:, 3:].T, normals)
                config.wrench_regularizer = 0.0  # a params key ferrari_canny_L1 reads (default 1e-10)
                bare = metrics.ferrari_canny_L1(w[:, :3].T, w[:, 3:].T, normals, soft_fingers=False, params=config)
            finally:
                cvxopt.solvers.options.clear()
                cvxopt.solvers.options.update(saved)
            out.append({"file": name, "sample": r["sample"], "contacts": r["contacts"], "ours": r["ours"],
                        "dexnet": r["dexnet"], "dexnet_tight": tight, "dexnet_tight_unregularized": float(bare),
                        "whole_min_norm": r["dexnet_whole_min_norm"],
                        "whole_min_norm_tight": tight_whole, "weights_over_1e-4": int(np.sum(v > 1e-4)),
                        "origin_offset": float(ConvexHull(g.T).equations[:, -1].max())})
    return out


def _rel(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else abs(a - b) / scale


def summary(rows: list[dict]) -> dict:
    ours = np.array([r["ours"] for r in rows])
    theirs = np.array([r["dexnet"] for r in rows])
    diff = np.abs(ours - theirs)
    rel = np.array([_rel(a, b) for a, b in zip(ours, theirs)])
    worst = int(np.nanargmax(diff))
    both = (ours > 0) & (theirs > 0)
    return {"n": len(rows), "within_abs": float(np.mean(diff <= ABS_TOL)), "within_rel": float(np.mean(rel <= REL_TOL)),
            "max_abs": float(diff[worst]), "max_abs_sample": rows[worst]["sample"],
            "max_rel_both_positive": float(rel[both].max()) if both.any() else 0.0,
            "closure_ours": int((ours > 0).sum()), "closure_dexnet": int((theirs > 0).sum()),
            "verdict_agree": float(np.mean((ours > 0) == (theirs > 0))),
            "ours_only": [r["sample"] for r, a, b in zip(rows, ours, theirs) if a > 0 and not b > 0],
            "dexnet_only": [r["sample"] for r, a, b in zip(rows, ours, theirs) if b > 0 and not a > 0],
            "errors": sum("dexnet_error" in r for r in rows), "dexnet_s": float(sum(r["dexnet_s"] for r in rows))}


def markdown(per_file: dict, cases: list[dict], diag: list[dict], command: str, rev: str) -> str:
    outside = [d for d in diag if d["origin_offset"] > 0 and d["dexnet"] > 0]
    solver = [d for d in diag if d not in outside]
    worst = max((_rel(d["ours"], d["dexnet_tight_unregularized"]) for d in solver), default=0.0)
    lines = [f"Dex-Net `PointGraspMetrics3D.ferrari_canny_L1` (src/dexnet/grasping/quality.py, {rev}) called "
             "unchanged with its defaults (`wrench_norm_thresh` 1e-3, `wrench_regularizer` 1e-10, cvxopt's default "
             "tolerances, pyhull `qconvex i Qt`), hard contacts (`soft_fingers` False), `torque_scaling` = 1 / radius; "
             "its inputs are graspeval's own contacts and cone edges (mu 0.5, 8 edges) as `evaluate --q1` builds them, "
             "torques about the mean object vertex. Needs `cvxopt` and `pyhull` (PyPI).", "",
             f"Differences: {len(outside)} sample(s) where Dex-Net is > 0 with the origin outside the hull (its "
             "whole-hull min norm is below `wrench_norm_thresh`, so it goes on to the facet distances); "
             f"{len(solver)} other sample(s) beyond 1e-6 relative, all within {worst:.1e} relative of ours once "
             "cvxopt's tolerances are 1e-12 and the regularizer 0 (QP accuracy: an error e in the squared norm moves "
             "the distance by e / 2q).", "",
             "| file | samples | with force closure (ours / Dex-Net) | verdicts agree | within 1e-3 abs | "
             "within 1e-6 rel | largest abs difference (sample) | largest rel difference, both > 0 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, s in per_file.items():
        lines.append(f"| {name} | {s['n']} | {s['closure_ours']} / {s['closure_dexnet']} | {100 * s['verdict_agree']:.1f}% "
                     f"| {100 * s['within_abs']:.1f}% | {100 * s['within_rel']:.1f}% | {s['max_abs']:.2e} "
                     f"({s['max_abs_sample']}) | {s['max_rel_both_positive']:.2e} |")
    lines += ["", "| analytic case (tests) | graspeval q1 | Dex-Net ferrari_canny_L1 | difference |", "|---|---|---|---|"]
    for c in cases:
        lines.append(f"| {c['case']} | {c['ours']:.10g} | {c['dexnet']:.10g} | {abs(c['ours'] - c['dexnet']):.2e} |")
    lines += ["", "Samples differing by more than 1e-6 relative, again with cvxopt's tolerances at 1e-12 (abstol, reltol, "
              "feastol), also with `wrench_regularizer` 0, Dex-Net's whole-hull min norm (its `wrench_norm_thresh` "
              "test, 1e-3) and weights > 1e-4 (its "
              "interior test, > 5), and the origin's side of the hull (largest facet offset; > 0: outside):", "",
              "| file | sample | contacts | graspeval q1 | Dex-Net | Dex-Net, tight cvxopt | whole-hull min norm "
              "(tight) | Dex-Net, tight, regularizer 0 | weights > 1e-4 | origin offset |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for d in diag:
        lines.append(f"| {d['file']} | {d['sample']} | {d['contacts']} | {d['ours']:.6e} | {d['dexnet']:.6e} | "
                     f"{d['dexnet_tight']:.6e} | {d['whole_min_norm']:.2e} ({d['whole_min_norm_tight']:.2e}) | "
                     f"{d['dexnet_tight_unregularized']:.6e} | "
                     f"{d['weights_over_1e-4']} | {d['origin_offset']:.2e} |")
    lines += ["", f"Reproduce: `{command}`"]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dexnet", type=Path, required=True, help="a Dex-Net checkout (holds src/dexnet/grasping)")
    ap.add_argument("--dexnet-rev", default="revision not given", help="the Dex-Net commit, for the report")
    ap.add_argument("--files", nargs="+", default=list(FILES))
    ap.add_argument("--n", type=int, default=None, help="first N samples of each file (default all)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--write-report", action="store_true", help=f"write the section {SECTION!r} of reports/benchmarks.md")
    args = ap.parse_args()
    metrics, config_cls = load_dexnet(args.dexnet.resolve())
    cases = analytic_cases(metrics, config_cls)
    rows = {name: demo_file(metrics, config_cls, name, args.n) for name in args.files}
    per_file = {name: summary(r) for name, r in rows.items()}
    diag = diagnose(metrics, config_cls, rows)
    for file_rows in rows.values():
        for r in file_rows:
            r.pop("_inputs", None)
    command = ("PYTHONPATH=. .venv/bin/python scripts/q1_dexnet_study.py --dexnet DEXNET_DIR --dexnet-rev "
               f"'{args.dexnet_rev}' --write-report") + (
        f" --n {args.n}" if args.n else "") + ("" if args.files == list(FILES) else " --files " + " ".join(args.files))
    md = markdown(per_file, cases, diag, command, args.dexnet_rev)
    print(md)
    print(json.dumps(per_file, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"summary": per_file, "cases": cases, "diagnosis": diag, "rows": rows}, indent=1))
    if args.write_report:
        from graspeval.report.benchmark_section import machine_description, write_section

        write_section(SECTION, f"Machine: {machine_description()}.\n\n{md}")


if __name__ == "__main__":
    main()
