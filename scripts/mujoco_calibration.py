"""Calibrate the MuJoCo cross-check against pybullet on synthetic grasps; report agreement on a held-out set.

Usage: python scripts/mujoco_calibration.py --out DIR [--n 128] [--calib-seed 1,4] [--heldout-seed 2] [--no-demo]
       [--hand-parts 48,128]

1. Synthesises grasps without the SD rejection rule (uvmodel.data.grasps, as scripts/sd_convex_study.py
   does, gravity along each grasp's own direction), ``--n`` per seed: calibration (the union over
   ``--calib-seed``) and held-out (``--heldout-seed``), disjoint seeds.
2. Simulates every sample with the production SD hook (``make_simulator``): the pybullet protocol
   (concave hand), pybullet on the convex hand parts, MuJoCo with the current defaults. Cached in DIR.
3. Compiles every calibration scene once in MuJoCo and searches MuJoCo's contact parameters
   (``MujocoConfig``) coarse to fine: cone x friction x margin, then impedance and time constant around
   the best, then a fine ring around that. The objective is the stable/unstable agreement (2 cm) with
   pybullet on the *same* convex hand, ties broken by Pearson r; nothing from the held-out set is used.
4. Reports both the previous defaults and the chosen set on calibration, held-out and (unless
   ``--no-demo``) the demo ground truth; writes reports/mujoco_calibration.json (the record that
   ``graspeval.physics.mujoco_config.MUJOCO_CALIBRATION`` must equal) and the section
   "MuJoCo cross-check calibration" of reports/benchmarks.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# MuJoCo's own contact defaults with the pyramidal cone: the cross-check's parameters before this calibration
PREVIOUS = dict(cone="pyramidal", impratio=1.0, margin_m=0.0, solref=(0.02, 1.0), solimp=(0.9, 0.95, 0.001),
                friction=None, substeps=1)
# The set the calibration of 2026-12-15 chose (MuJoCo's object body then: per-part inertia in model axes)
EARLIER = dict(cone="elliptic", impratio=3.0, margin_m=0.0009, solref=(0.015, 1.0), solimp=(0.6, 0.7, 0.002),
               friction=None, substeps=1)
RECORD = ROOT / "reports" / "mujoco_calibration.json"
PAIR_NAMES = {"engine": "same convex hand: pybullet vs MuJoCo", "protocol_vs_mujoco": "pybullet protocol vs MuJoCo",
              "geometry": "pybullet protocol vs pybullet convex hand"}


@dataclasses.dataclass
class SampleSet:
    """One set's scenes (compiled MuJoCo models) and its pybullet SDs, cm."""

    name: str
    ids: list[str]
    sd_protocol: list[float | None]
    sd_convex: list[float | None]
    models: list  # mujoco.MjModel per sample (None: failed to compile)


def _simulate_pybullet(pred: Path, cache: Path) -> dict:
    """sd_cm / sd_convex_hand_cm per sample through the production SD hook; cached as JSON."""
    if cache.is_file():
        return json.loads(cache.read_text())
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.simulator import make_simulator

    hs = read_hand_set(pred)
    faces, library = load_topology(hs.hand_model).faces, ObjectLibrary()
    sim = make_simulator(hs.hand_model)
    out = {"sample_id": [], "sd_cm": [], "sd_convex_hand_cm": [], "sim_error": []}
    t0 = time.perf_counter()
    for i, sid in enumerate(hs.sample_id):
        row = sim(hs.hand_verts[i], faces, library.get(str(hs.object_id[i])), hs.object_pose[i])
        for key in out:
            out[key].append(str(sid) if key == "sample_id" else row[key])
        if (i + 1) % 25 == 0:
            print(f"  pybullet {pred.parent.name}: {i + 1}/{len(hs.sample_id)} ({time.perf_counter() - t0:.0f} s)", flush=True)
    cache.write_text(json.dumps(out))
    return out


def load_set(name: str, pred: Path, out: Path) -> SampleSet:
    """Simulate (or read back) the pybullet SDs of ``pred`` and compile its MuJoCo scenes once."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.config import SimulationError
    from graspeval.physics.mujoco_sd import compile_scene
    from graspeval.physics.simulator import hand_labels_for

    pb = _simulate_pybullet(pred, out / f"pybullet-{name}.json")
    hs = read_hand_set(pred)
    faces, library = load_topology(hs.hand_model).faces, ObjectLibrary()
    labels = hand_labels_for(hs.hand_model)
    models = []
    for i in range(len(hs.sample_id)):
        obj = library.get(str(hs.object_id[i]))
        try:
            models.append(compile_scene(hs.hand_verts[i], faces, obj.convex_parts(), hs.object_pose[i],
                                        object_com=np.asarray(obj.vertices, np.float64).mean(axis=0),
                                        hand_labels=labels))
        except SimulationError:
            models.append(None)
    return SampleSet(name, pb["sample_id"], pb["sd_cm"], pb["sd_convex_hand_cm"], models)


# Knobs outside MujocoConfig, tried one at a time (they did not help, so the cross-check does not expose them)
def _no_multiccd(model):
    import mujoco

    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)


def _bullet_damping(model):
    model.dof_damping[:3] = 0.04  # Bullet's linear damping 0.04 1/s on a 1 kg body


def _noslip(model):
    model.opt.noslip_iterations = 10


def _implicitfast(model):
    import mujoco

    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


EXTRA = {"multiccd off": _no_multiccd, "linear damping 0.04 (Bullet's)": _bullet_damping,
         "noslip 10 iterations": _noslip, "implicitfast integrator": _implicitfast}


def mujoco_sds(samples: SampleSet, mj, extra=None) -> list[float | None]:
    """SD in cm of every sample of the set under MuJoCo parameters ``mj`` (a MujocoConfig), plus an
    optional ``extra(model)`` tweak outside MujocoConfig (EXTRA); every model is reset afterwards."""
    import mujoco

    from graspeval.physics.config import SimConfig, SimulationError
    from graspeval.physics.mujoco_sd import configure_model, step_model

    config = SimConfig(hand_geometry="convex", mujoco=mj)
    out: list[float | None] = []
    for model in samples.models:
        if model is None:
            out.append(None)
            continue
        configure_model(model, config)
        if extra is not None:
            flags, damping = model.opt.disableflags, model.dof_damping.copy()
            noslip, integrator = model.opt.noslip_iterations, model.opt.integrator
            extra(model)
        try:
            start, end, _ = step_model(model, config)
            out.append(100.0 * float(np.linalg.norm(end - start)))
        except SimulationError:
            out.append(None)
        finally:
            if extra is not None:
                model.opt.disableflags, model.dof_damping[:] = flags, damping
                model.opt.noslip_iterations, model.opt.integrator = noslip, integrator
    return out


def pair_stats(samples: SampleSet, sd_mujoco: list[float | None]) -> dict:
    """The cross-check's own pair statistics (graspeval.physics.crosscheck) of one set."""
    from graspeval.physics.crosscheck import crosscheck_summary

    rows = [{"sample_id": s, "sd_cm": a, "sd_convex_hand_cm": b, "sd_mujoco_cm": c}
            for s, a, b, c in zip(samples.ids, samples.sd_protocol, samples.sd_convex, sd_mujoco)]
    return crosscheck_summary(rows)["pairs"]


def _score(pairs: dict) -> tuple[float, float]:
    engine = pairs["engine"]
    return engine["agreement_rate"], engine["pearson_r"] or -1.0


def search(calib: SampleSet, log: Path) -> tuple[object, list[dict]]:
    """Coarse-to-fine search on the calibration set; every evaluated candidate is appended to ``log``."""
    from graspeval.physics.mujoco_config import MujocoConfig

    tried: dict[str, dict] = {}
    if log.is_file():
        for line in log.read_text().splitlines():
            row = json.loads(line)
            tried[row["key"]] = row

    def evaluate(candidates: list[MujocoConfig], stage: str) -> MujocoConfig:
        for mj in candidates:
            key = json.dumps(mj.to_dict(), sort_keys=True)
            if key not in tried:
                pairs = pair_stats(calib, mujoco_sds(calib, mj))
                tried[key] = {"key": key, "stage": stage, "config": mj.to_dict(), "pairs": pairs}
                with log.open("a") as f:
                    f.write(json.dumps(tried[key]) + "\n")
                e = pairs["engine"]
                print(f"  [{stage}] {key}: engine {e['agreement_rate']:.3f} r {e['pearson_r']:.3f}, "
                      f"protocol {pairs['protocol_vs_mujoco']['agreement_rate']:.3f}", flush=True)
        best = max(candidates, key=lambda mj: _score(tried[json.dumps(mj.to_dict(), sort_keys=True)]["pairs"]))
        print(f"  best after {stage}: {best}", flush=True)
        return best

    base = dict(PREVIOUS, solimp=(0.9, 0.95, 0.001))
    coarse = [MujocoConfig(**{**base, "cone": cone, "friction": friction, "margin_m": margin})
              for cone in ("pyramidal", "elliptic") for friction in (None, 9.0)
              for margin in (0.0, 0.0005, 0.001, 0.0015, 0.002, 0.0025, 0.003)]
    best = evaluate(coarse, "coarse: cone x friction (3: the protocol's per body, 9: Bullet's product) x margin")
    contact = [dataclasses.replace(best, margin_m=margin, solimp=(dmin, dmin + 0.1 if dmin < 0.9 else 0.95, 0.001),
                                   solref=(tc, 1.0))
               for margin in sorted({0.00075, 0.001, 0.00125, 0.0015, best.margin_m})
               for dmin in (0.9, 0.8, 0.7, 0.6, 0.5) for tc in (0.02, 0.03)]
    best = evaluate(contact, "contact: margin x impedance x time constant")
    d = best.solimp
    fine = [dataclasses.replace(best, margin_m=round(best.margin_m + dm, 6), solimp=(d[0], d[1], width),
                                solref=(tc, 1.0), impratio=imp)
            for dm in (-0.0001, 0.0, 0.0001) for width in (0.001, 0.002) for tc in (0.015, best.solref[0])
            for imp in (1.0, 3.0)]
    fine.append(dataclasses.replace(best, substeps=4))
    best = evaluate(fine, "fine: margin +-0.1 mm x impedance width x time constant x impratio, substeps")
    return best, list(tried.values())


def noise_floor(pred: Path, best, out: Path, k: int = 3, seed: int = 0) -> dict:
    """Each engine against itself with the whole scene translated by ``k`` sub-millimetre offsets
    (graspeval.physics.jitter), and pybullet vs MuJoCo at each offset, on the convex hand; cached as JSON."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.config import SimConfig, SimulationError
    from graspeval.physics.crosscheck import crosscheck_summary
    from graspeval.physics.jitter import JITTER_MAX_OFFSET_M, jitter_offsets, translate_scene
    from graspeval.physics.mujoco_sd import simulate_mujoco
    from graspeval.physics.pybullet_sd import PybulletSession
    from graspeval.physics.simulator import hand_labels_for

    cache = out / f"noise-{pred.parent.name}-k{k}-seed{seed}.json"
    key = json.dumps(best.to_dict(), sort_keys=True)
    sds = json.loads(cache.read_text()) if cache.is_file() else {}
    if sds.get("mujoco_config") != key:
        hs = read_hand_set(pred)
        faces, library = load_topology(hs.hand_model).faces, ObjectLibrary()
        labels, config = hand_labels_for(hs.hand_model), SimConfig(hand_geometry="convex", mujoco=best)
        offsets = [np.zeros(3)] + list(jitter_offsets(k, seed, JITTER_MAX_OFFSET_M))
        sds = {"mujoco_config": key, "pybullet": [], "mujoco": []}
        with PybulletSession(config) as session:
            for i in range(len(hs.sample_id)):
                obj = library.get(str(hs.object_id[i]))
                parts, com = obj.convex_parts(), np.asarray(obj.vertices, np.float64).mean(axis=0)
                row_pb, row_mj = [], []
                for offset in offsets:
                    hv, pose = translate_scene(np.asarray(hs.hand_verts[i], np.float64),
                                               np.asarray(hs.object_pose[i], np.float64), offset)
                    for row, run in ((row_pb, lambda: session.simulate(hv, faces, parts, pose, object_key=obj.object_id,
                                                                       object_com=com, hand_labels=labels)),
                                     (row_mj, lambda: simulate_mujoco(hv, faces, parts, pose, config, object_com=com,
                                                                      hand_labels=labels))):
                        try:
                            row.append(100.0 * run().sd_m)
                        except SimulationError:
                            row.append(None)
                sds["pybullet"].append(row_pb)
                sds["mujoco"].append(row_mj)
        cache.write_text(json.dumps(sds))

    def rate(a_col, b_col):
        rows = [{"sample_id": str(i), "sd_cm": a, "sd_mujoco_cm": b} for i, (a, b) in enumerate(zip(a_col, b_col))]
        return crosscheck_summary(rows)["pairs"]["protocol_vs_mujoco"]["agreement_rate"]

    pb, mj = sds["pybullet"], sds["mujoco"]
    col = lambda rows, j: [r[j] for r in rows]  # noqa: E731
    self_pb = [rate(col(pb, 0), col(pb, j)) for j in range(1, k + 1)]
    self_mj = [rate(col(mj, 0), col(mj, j)) for j in range(1, k + 1)]
    cross = [rate(col(pb, j), col(mj, j)) for j in range(k + 1)]
    disagree = [(a, b) for a, b in zip(col(pb, 0), col(mj, 0)) if a is not None and b is not None and (a < 2) != (b < 2)]
    return {"k": k, "seed": seed, "pybullet_min": min(self_pb), "pybullet_max": max(self_pb),
            "mujoco_min": min(self_mj), "mujoco_max": max(self_mj), "cross_min": min(cross), "cross_max": max(cross),
            "n_disagree": len(disagree), "near": sum(abs(a - 2) < 1 and abs(b - 2) < 1 for a, b in disagree)}


def hand_parts_study(pred: Path, protocol_sd: list, n_parts: list[int], out: Path) -> list[dict]:
    """Geometry alone: pybullet protocol vs pybullet on a convex hand of ``n`` surface clusters per entry
    (instead of one hull per skinning part); cached as JSON. What a finer convex hand could win."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.io.schema import read_hand_set
    from graspeval.physics.config import SimConfig
    from graspeval.physics.crosscheck import crosscheck_summary
    from graspeval.physics.hand_parts import labels_from_surface_clusters
    from graspeval.physics.simulator import SDSimulator

    hs = read_hand_set(pred)
    faces, library = load_topology(hs.hand_model).faces, ObjectLibrary()
    rows = []
    for n in n_parts:
        cache = out / f"hand-parts-{n}.json"
        if cache.is_file():
            sds = json.loads(cache.read_text())
        else:  # one topology: cluster the first pose's surface graph and keep those labels for every sample
            labels = labels_from_surface_clusters(np.asarray(hs.hand_verts[0], np.float64), faces, n)
            sim = SDSimulator(config=SimConfig(hand_geometry="convex"), engines=("pybullet",), hand_labels=labels)
            sds = [sim(hs.hand_verts[i], faces, library.get(str(hs.object_id[i])), hs.object_pose[i])["sd_cm"]
                   for i in range(len(hs.sample_id))]
            cache.write_text(json.dumps(sds))
        summary = crosscheck_summary([{"sample_id": str(s), "sd_cm": a, "sd_convex_hand_cm": b}
                                      for s, a, b in zip(hs.sample_id, protocol_sd, sds)])
        rows.append({"n_parts": n, **summary["pairs"]["geometry"]})
        print(f"  hand parts {n}: protocol vs convex agreement {rows[-1]['agreement_rate']:.3f}", flush=True)
    return rows


def one_factor_variants(previous, best) -> list[tuple[str, object, object]]:
    """(label, MujocoConfig, extra) pairs: each factor changed alone from the previous defaults, then each
    calibrated choice undone alone."""
    r = dataclasses.replace
    out = [("previous defaults", previous, None)]
    out += [(f"previous + {label}", mj, None) for label, mj in (
        ("friction 9 (Bullet's product 3 x 3)", r(previous, friction=9.0)), ("elliptic cone", r(previous, cone="elliptic")),
        ("margin 1 mm", r(previous, margin_m=0.001)), ("margin 2 mm (Bullet's 1 mm per hull)", r(previous, margin_m=0.002)),
        ("stiffest contact (solref 2 dt = 0.0083 s)", r(previous, solref=(0.0083, 1.0))),
        ("stiffer impedance (0.95, 0.99)", r(previous, solimp=(0.95, 0.99, 0.001))),
        ("4 substeps", r(previous, substeps=4)))]
    out += [(f"previous + {label}", previous, extra) for label, extra in EXTRA.items()]
    out.append(("calibrated", best, None))
    undo = [("cone", r(best, cone=previous.cone)), ("margin", r(best, margin_m=previous.margin_m)),
            ("impedance", r(best, solimp=previous.solimp)), ("time constant", r(best, solref=previous.solref)),
            ("friction", r(best, friction=previous.friction)), ("friction 9 instead", r(best, friction=9.0))]
    out += [(f"calibrated, {label} undone" if "instead" not in label else f"calibrated, {label}", mj, None)
            for label, mj in undo if mj != best]
    out += [(f"calibrated + {label}", best, extra) for label, extra in EXTRA.items()]
    return out


def pybullet_facts() -> dict[str, float]:
    """Measured pybullet behaviour behind the MuJoCo choices: margin, friction and restitution rules (metres, ratios)."""
    import pybullet as p

    def box(half):
        return [[x, y, z] for x in (-half[0], half[0]) for y in (-half[1], half[1]) for z in (-half[2], half[2])]

    cid = p.connect(p.DIRECT)
    try:
        def world(gravity, plate_friction, plate_restitution):
            p.resetSimulation(physicsClientId=cid)
            p.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSolverIterations=150, physicsClientId=cid)
            p.setGravity(*gravity, physicsClientId=cid)
            plate = p.createMultiBody(0, p.createCollisionShape(p.GEOM_MESH, vertices=box((0.5, 0.5, 0.01)),
                                                                physicsClientId=cid),
                                      basePosition=[0, 0, -0.01], physicsClientId=cid)
            p.changeDynamics(plate, -1, lateralFriction=plate_friction, restitution=plate_restitution, physicsClientId=cid)

        def body(half, z, friction, restitution):
            b = p.createMultiBody(1, p.createCollisionShape(p.GEOM_MESH, vertices=box(half), physicsClientId=cid),
                                  basePosition=[0, 0, z], physicsClientId=cid)
            p.changeDynamics(b, -1, lateralFriction=friction, restitution=restitution, physicsClientId=cid)
            return b

        def z_of(b, steps):
            zs = []
            for _ in range(steps):
                p.stepSimulation(physicsClientId=cid)
                zs.append(p.getBasePositionAndOrientation(b, physicsClientId=cid)[0][2])
            return np.array(zs)

        world((0, 0, -9.8), 3.0, 0.0)
        rest_gap = float(z_of(body((0.02,) * 3, 0.03, 3.0, 0.0), 240)[-1] - 0.02)

        def slides(f_plate, f_box, tan):  # a flat 10 x 10 x 0.5 cm box on a plate, gravity tilted to slope tan
            a = np.arctan(tan)
            world((9.8 * np.sin(a), 0, -9.8 * np.cos(a)), f_plate, 0.0)
            b = body((0.05, 0.05, 0.0025), 0.0045, f_box, 0.0)
            z_of(b, 240)
            return abs(p.getBasePositionAndOrientation(b, physicsClientId=cid)[0][0]) > 0.01

        def bounce(r_plate, r_box):  # drop a 4 cm box from 3 cm: height regained after the first impact
            world((0, 0, -9.8), 3.0, r_plate)
            zs = z_of(body((0.02,) * 3, 0.052, 3.0, r_box), 72)
            i = int(np.argmin(zs[:40]))
            return float(zs[i:].max() - zs[i])

        return {"resting_gap_m": rest_gap,
                "holds_tan_2_7_with_1_and_3": float(not slides(1.0, 3.0, 2.75)),
                "slides_tan_3_7_with_1_and_3": float(slides(1.0, 3.0, 3.73)),
                "holds_tan_8_1_with_3_and_3": float(not slides(3.0, 3.0, 8.14)),
                "slides_tan_11_4_with_3_and_3": float(slides(3.0, 3.0, 11.43)),
                "bounce_m_restitution_0_and_0_5": bounce(0.0, 0.5), "bounce_m_restitution_0_and_0": bounce(0.0, 0.0),
                "bounce_m_restitution_0_5_and_0_5": bounce(0.5, 0.5)}
    finally:
        p.disconnect(physicsClientId=cid)


def _row(set_name: str, label: str, pairs: dict) -> list[str]:
    cells = [set_name, label]
    for name in ("engine", "protocol_vs_mujoco"):
        p = pairs[name]
        cells += [f"{p['agreement_rate']:.3f} ({p['n'] - len(p['disagreeing_ids'])}/{p['n']})", f"{p['pearson_r']:.3f}",
                  f"{p['mean_abs_diff_cm']:.2f}"]
    cells.append(f"{pairs['geometry']['agreement_rate']:.3f}")
    return cells


def _seeds(text: str) -> list[int]:
    return [int(x) for x in str(text).split(",") if x.strip()]


def _concat(name: str, parts: list[SampleSet]) -> SampleSet:
    return SampleSet(name, sum((p.ids for p in parts), []), sum((p.sd_protocol for p in parts), []),
                     sum((p.sd_convex for p in parts), []), sum((p.models for p in parts), []))


def load_sets(args) -> tuple[dict[str, SampleSet], Path]:
    """calibration (the union over --calib-seed), held-out and demo sets; the first calibration file."""
    from _common import write_grasp_file

    groups: dict[str, list[SampleSet]] = {"calibration": [], "held-out": []}
    first = None
    for name, seeds in (("calibration", _seeds(args.calib_seed)), ("held-out", _seeds(args.heldout_seed))):
        for seed in seeds:
            folder = args.out / f"{name}-{seed}"
            folder.mkdir(parents=True, exist_ok=True)
            pred = folder / "grasps.npz"
            if not pred.is_file():
                write_grasp_file(pred, args.n, seed)
            part = load_set(folder.name, pred, args.out)
            part.ids = [f"{seed}/{i}" for i in part.ids]  # seeds reuse ids
            groups[name].append(part)
            first = first or pred
    sets = {name: _concat(name, parts) for name, parts in groups.items()}
    if not args.no_demo:
        sets["demo ground truth"] = load_set("demo", ROOT / "assets" / "demo" / "gt.npz", args.out)
    return sets, first


def _record(table: dict, best):
    import mujoco

    from graspeval.physics.mujoco_config import MujocoCalibration

    held = table["held-out"]["calibrated"]
    return MujocoCalibration(
        n_heldout=held["engine"]["n"], engine_agreement=round(held["engine"]["agreement_rate"], 4),
        engine_pearson_r=round(held["engine"]["pearson_r"], 4),
        protocol_agreement=round(held["protocol_vs_mujoco"]["agreement_rate"], 4),
        protocol_pearson_r=round(held["protocol_vs_mujoco"]["pearson_r"], 4),
        geometry_agreement=round(held["geometry"]["agreement_rate"], 4), config=best, mujoco_version=mujoco.__version__)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--n", type=int, default=128, help="grasps per seed")
    parser.add_argument("--calib-seed", default="1", help="seed(s) of the calibration grasps, e.g. 1,4 (their union)")
    parser.add_argument("--heldout-seed", default="2", help="seed(s) of the held-out grasps")
    parser.add_argument("--no-demo", action="store_true", help="leave out the demo ground truth")
    parser.add_argument("--hand-parts", default="", help="e.g. 48,128: geometry study with that many surface "
                        "clusters as the convex hand (first calibration seed, pybullet)")
    args = parser.parse_args(argv)
    from graspeval.report.benchmark_section import machine_description, write_section
    from _common import OBJECTS

    from graspeval.physics.mujoco_config import CALIBRATION_SECTION, MujocoConfig

    t0 = time.perf_counter()
    sets, first = load_sets(args)
    log = args.out / f"search-n{args.n}-seed{args.calib_seed.replace(',', '+')}.jsonl"
    best, tried = search(sets["calibration"], log)
    previous = MujocoConfig(**PREVIOUS)
    configs = (("previous", previous), ("calibrated 2026-12-15", MujocoConfig(**EARLIER)), ("calibrated", best))
    table = {name: {label: pair_stats(s, mujoco_sds(s, mj)) for label, mj in configs} for name, s in sets.items()}
    ablation = []
    for label, mj, extra in one_factor_variants(previous, best):
        cells = {name: pair_stats(sets[name], mujoco_sds(sets[name], mj, extra)) for name in ("calibration", "held-out")}
        for pairs in cells.values():  # the ids are in the main table; here they would only bulk up the record
            for p in pairs.values():
                p.pop("disagreeing_ids")
        ablation.append({"variant": label, "config": mj.to_dict(), **cells})
        print(f"  one factor: {label}: engine {cells['calibration']['engine']['agreement_rate']:.3f} / "
              f"{cells['held-out']['engine']['agreement_rate']:.3f}", flush=True)
    facts = pybullet_facts()
    noise = noise_floor(args.out / f"held-out-{_seeds(args.heldout_seed)[0]}" / "grasps.npz", best, args.out)
    n_first = len(json.loads((args.out / f"pybullet-{first.parent.name}.json").read_text())["sd_cm"])
    parts = hand_parts_study(first, sets["calibration"].sd_protocol[:n_first], _seeds(args.hand_parts), args.out)
    RECORD.write_text(json.dumps({"calibrated": _record(table, best).to_dict(), "table": table, "one_factor": ablation,
                                  "pybullet_facts": facts, "hand_parts": parts, "noise_floor": noise, "n_candidates": len(tried),
                                  "command": _command(args)}, indent=1) + "\n")
    if best != MujocoConfig():
        print(f"NOTE: the chosen parameters differ from MujocoConfig()'s defaults; set them there: {best}")
    md = (_markdown(args, sets, table, best, previous, len(tried), time.perf_counter() - t0, OBJECTS)
          + _findings_md(table, ablation, parts, best, noise) + _ablation_md(ablation, facts)
          + _parts_md(parts, _first_geometry(args, first, sets)))
    write_section(CALIBRATION_SECTION, f"Machine: {machine_description()}.\n\n{md}")
    print(md)


def _command(args) -> str:
    return (f".venv/bin/python scripts/mujoco_calibration.py --out DIR --n {args.n} --calib-seed {args.calib_seed} "
            f"--heldout-seed {args.heldout_seed}" + (" --no-demo" if args.no_demo else "")
            + (f" --hand-parts {args.hand_parts}" if args.hand_parts else ""))


def _markdown(args, sets, table, best, previous, n_tried, wall, objects) -> str:
    from graspeval.physics.mujoco_config import MujocoConfig

    header = ("| set | MuJoCo parameters | same convex hand: agreement (2 cm) | Pearson r | mean abs diff cm "
              "| protocol vs MuJoCo: agreement | Pearson r | mean abs diff cm | protocol vs pybullet convex hand |\n"
              "|---|---|---|---|---|---|---|---|---|\n")
    rows = "".join("| " + " | ".join(_row(f"{name} ({len(sets[name].ids)})", label, table[name][label])) + " |\n"
                   for name in table for label in table[name])
    return (f"Calibration: {len(sets['calibration'].ids)} synthetic grasps (seeds {args.calib_seed}); held-out: "
            f"{len(sets['held-out'].ids)} (seed {args.heldout_seed}); objects {', '.join(objects)}; synthesised "
            "without the SD rejection rule, gravity along each grasp's own direction. The search saw only the "
            f"calibration set ({n_tried} candidates, coarse to fine, objective: agreement on the same convex hand, "
            "then Pearson r).\n"
            f"Command: `{_command(args)}` ({wall:.0f} s for this run; resumable: DIR caches the grasps, the "
            "pybullet runs (about 2 s per sample on these shared cores) and the search log).\n\n"
            f"previous: `{previous}`.\n\ncalibrated 2026-12-15 (the earlier calibration's choice, on other grasps and "
            f"with MuJoCo's object body then in model axes with per-part inertia): `{MujocoConfig(**EARLIER)}`.\n\n"
            f"calibrated (the default, `graspeval.physics.mujoco_config.MujocoConfig`): "
            f"`{best}`.\n\n" + header + rows)


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


def _findings_md(table: dict, ablation: list[dict], parts: list[dict], best, noise: dict | None) -> str:
    """The conclusions, every figure and every direction of change taken from this run's results."""
    held, cal = table["held-out"], table["calibration"]
    one = {a["variant"]: a for a in ablation}
    q = chr(39)

    def rate(pairs, name="engine"):
        return pairs[name]["agreement_rate"]

    def agree(pairs, name="engine"):
        return f"{rate(pairs, name):.3f}"

    def held_one(label, name="engine"):
        return agree(one[label]["held-out"], name) if label in one else "-"

    def cal_one(label, name="engine"):
        return agree(one[label]["calibration"], name) if label in one else "-"

    engine_ok = rate(held["calibrated"]) >= 0.95
    lines = [
        "\nFindings (held-out set unless said otherwise; same convex hand unless said otherwise):\n",
        f"- Same convex hand: MuJoCo's defaults {agree(held['previous'])}, the 2026-12-15 set "
        f"{agree(held['calibrated 2026-12-15'])}, calibrated {agree(held['calibrated'])} (Pearson r "
        f"{held['previous']['engine']['pearson_r']:.3f} -> {held['calibrated']['engine']['pearson_r']:.3f}, mean abs "
        f"diff {held['previous']['engine']['mean_abs_diff_cm']:.2f} -> {held['calibrated']['engine']['mean_abs_diff_cm']:.2f} cm); "
        f"calibration set {agree(cal['calibrated'])}. Goal 0.95: "
        + ("reached." if engine_ok else
           f"not reached ({held['calibrated']['engine']['n'] - round(rate(held['calibrated']) * held['calibrated']['engine']['n'])} "
           "held-out grasps disagree; one grasp is 0.8 points). The search fits its 128 calibration grasps"
           + ("; each engine's own noise: next line." if noise else ".")),
    ]
    if noise:
        lines.append(
            f"- Each engine against itself, the whole held-out scene translated by {noise['k']} sub-millimetre offsets "
            f"(seed {noise['seed']}, at most 0.5 mm per axis): pybullet convex hand agrees with itself "
            f"{noise['pybullet_min']:.3f}-{noise['pybullet_max']:.3f}, MuJoCo {noise['mujoco_min']:.3f}-{noise['mujoco_max']:.3f}; "
            f"pybullet vs MuJoCo at each offset {noise['cross_min']:.3f}-{noise['cross_max']:.3f}"
            + (": the engines' disagreement is systematic, not either engine's discretisation noise."
               if min(noise["pybullet_min"], noise["mujoco_min"]) > noise["cross_max"] else ".")
            + f" Of the disagreeing held-out grasps, {noise['near']} of {noise['n_disagree']} have both SDs within "
            "1 cm of the 2 cm threshold.")
    margin_line = ("- Margin: pybullet's hulls touch about 2 mm apart (facts below), MuJoCo's bare hulls at 0, so a "
                   "finger a millimetre off the object holds it only in pybullet. Margin alone: "
                   f"1 mm {held_one('previous + margin 1 mm')}, 2 mm {held_one('previous + margin 2 mm (Bullet' + q + 's 1 mm per hull)')}; "
                   f"undoing it in the calibrated set: {held_one('calibrated, margin undone')}. The search chose "
                   f"{1000 * best.margin_m:.1f} mm")
    margin_line += (", below Bullet's 2 mm." if best.margin_m < 0.002 else ".")
    lines.append(margin_line)
    lines.append(f"- Friction cone: elliptic alone {held_one('previous + elliptic cone')}; the calibrated set with the "
                 f"other cone {held_one('calibrated, cone undone')} (calibrated: {best.cone}).")
    friction = ("- Friction coefficient: Bullet multiplies the two bodies' values (3 x 3 = 9), MuJoCo takes the larger "
                f"of the two geoms' (3 with the protocol's values). With MuJoCo's pyramidal defaults, 9 on both sides "
                f"gives {held_one('previous + friction 9 (Bullet' + q + 's product 3 x 3)')} (objects slip that pybullet "
                "holds). ")
    if best.friction == 9.0:
        friction += (f"With the elliptic cone the search chose 9, Bullet's product (calibration {agree(cal['calibrated'])} "
                     f"against {cal_one('calibrated, friction undone')} with 3; held-out {agree(held['calibrated'])} "
                     f"against {held_one('calibrated, friction undone')}).")
    else:
        friction += (f"The calibrated set with 9: {held_one('calibrated, friction 9 instead')} (calibration "
                     f"{cal_one('calibrated, friction 9 instead')}), against {agree(held['calibrated'])} with "
                     f"{best.friction if best.friction is not None else 'the protocol' + q + 's 3'}.")
    lines += [friction, "- Restitution: none to miss (Bullet multiplies 0.5 by the hand's 0)."]
    soft = (f"- Contact softness: solref 2 dt {held_one('previous + stiffest contact (solref 2 dt = 0.0083 s)')}, "
            f"impedance 0.95/0.99 {held_one('previous + stiffer impedance (0.95, 0.99)')} from MuJoCo's defaults "
            f"({held_one('previous defaults')}); calibrated: solref {tuple(best.solref)}, solimp {tuple(best.solimp)}")
    soft += "".join(f"; {what} undone: {held_one(label)} (calibration {cal_one(label)})"
                    for what, label in (("impedance", "calibrated, impedance undone"),
                                        ("time constant", "calibrated, time constant undone")) if label in one)
    lines.append(soft + ". Choosing by the held-out set would void it as a test.")
    steps = {k: held_one(f"previous + {k}") for k in ("4 substeps", "implicitfast integrator",
                                                       "linear damping 0.04 (Bullet" + q + "s)", "noslip 10 iterations")}
    base = rate(one["previous defaults"]["held-out"]) if "previous defaults" in one else None
    spread = max(abs(float(v) - base) for v in steps.values() if v != "-") if base is not None else None
    lines.append(f"- Time step, integrator, damping, noslip, each alone from MuJoCo's defaults "
                 f"({held_one('previous defaults')}): " + ", ".join(f"{k} {v}" for k, v in steps.items())
                 + (f" (at most {100 * spread:.1f} points)" if spread is not None else "")
                 + f"; multiccd off {held_one('previous + multiccd off')} (on by default in MuJoCo {_mujoco_version()}).")
    worse = rate(held["previous"], "protocol_vs_mujoco") > rate(held["calibrated"], "protocol_vs_mujoco")
    lines.append(
        f"- Protocol vs MuJoCo: MuJoCo's defaults {agree(held['previous'], 'protocol_vs_mujoco')}, the 2026-12-15 set "
        f"{agree(held['calibrated 2026-12-15'], 'protocol_vs_mujoco')}, calibrated "
        f"{agree(held['calibrated'], 'protocol_vs_mujoco')}. Goal 0.90: "
        + ("reached." if rate(held["calibrated"], "protocol_vs_mujoco") >= 0.90 else
           "not reached, and an engine calibrated to agree with pybullet on the convex hand cannot be expected to: "
           f"pybullet itself on the same convex hand agrees with its protocol (concave hand) for only "
           f"{agree(held['calibrated'], 'geometry')}.")
        + (f" Parameters that agree less with pybullet on the convex hand can agree more with the protocol (MuJoCo's "
           f"defaults: {agree(held['previous'])} with pybullet on the convex hand, "
           f"{agree(held['previous'], 'protocol_vs_mujoco')} with the protocol): their differences from pybullet "
           "partly offset the convex hulls' own, so the two goals pull the parameters apart; the search optimises "
           "the first." if worse else ""))
    if "demo ground truth" in table:
        demo = table["demo ground truth"]
        lines.append(f"- Demo ground truth (almost every grasp stable): same convex hand {agree(demo['previous'])} -> "
                     f"{agree(demo['calibrated'])}, protocol vs MuJoCo {agree(demo['previous'], 'protocol_vs_mujoco')} "
                     f"-> {agree(demo['calibrated'], 'protocol_vs_mujoco')} (convex vs concave hand in pybullet "
                     f"{agree(demo['calibrated'], 'geometry')}); Pearson r is low there because nearly every SD is small.")
    if parts:
        lines.append("- A finer convex hand (table at the end) changes the geometry gap by "
                     + ", ".join(f"{p['n_parts']} parts {p['agreement_rate']:.3f}" for p in parts) + ".")
    return "\n".join(lines) + "\n"


def _first_geometry(args, first: Path, sets: dict) -> dict:
    """The geometry pair (16 skinning parts) on the first calibration seed, the set the hand-parts study uses."""
    n = len(json.loads((args.out / f"pybullet-{first.parent.name}.json").read_text())["sd_cm"])
    calib = sets["calibration"]
    return pair_stats(SampleSet("first", calib.ids[:n], calib.sd_protocol[:n], calib.sd_convex[:n], calib.models[:n]),
                      [None] * n)["geometry"]


def _parts_md(parts: list[dict], base: dict) -> str:
    if not parts:
        return ""
    rows = "".join(f"| {p['n_parts']} surface clusters | {p['agreement_rate']:.3f} | {p['pearson_r']:.3f} |\n" for p in parts)
    return ("\nThe hand's representation alone (pybullet protocol vs pybullet convex hand, calibration set): no MuJoCo "
            "parameter can remove this part of the protocol-vs-MuJoCo gap.\n\n"
            "| convex hand | agreement (2 cm) | Pearson r |\n|---|---|---|\n"
            f"| 16 skinning parts (the cross-check's) | {base['agreement_rate']:.3f} | {base['pearson_r']:.3f} |\n" + rows)


def _ablation_md(ablation: list[dict], facts: dict) -> str:
    def cell(pairs: dict, name: str) -> str:
        p = pairs[name]
        return f"{p['agreement_rate']:.3f} (r {p['pearson_r']:.3f})"

    rows = "".join(f"| {a['variant']} | {cell(a['calibration'], 'engine')} | {cell(a['held-out'], 'engine')} | "
                   f"{cell(a['held-out'], 'protocol_vs_mujoco')} |\n" for a in ablation)
    return ("\nOne factor at a time (agreement at 2 cm, Pearson r in brackets):\n\n"
            "| MuJoCo variant | calibration: same convex hand | held-out: same convex hand | held-out: protocol vs MuJoCo |\n"
            "|---|---|---|---|\n" + rows +
            "\npybullet measured alone (`pybullet_facts` in the script): a 4 cm hull box rests "
            f"{1000 * facts['resting_gap_m']:.2f} mm above a hull plate (Bullet's 1 mm convex margin on each shape; "
            "MuJoCo's bare hulls touch at 0). Friction 1 on the plate and 3 on a flat box: it holds on a slope of "
            f"tan 2.75 ({'yes' if facts['holds_tan_2_7_with_1_and_3'] else 'no'}) and slides at tan 3.73 "
            f"({'yes' if facts['slides_tan_3_7_with_1_and_3'] else 'no'}); 3 and 3: holds at tan 8.14 "
            f"({'yes' if facts['holds_tan_8_1_with_3_and_3'] else 'no'}), slides at tan 11.43 "
            f"({'yes' if facts['slides_tan_11_4_with_3_and_3'] else 'no'}): Bullet multiplies the two frictions "
            "(the protocol's pair has 9), MuJoCo takes the larger (3). Restitution: a box dropped 3 cm onto the "
            f"plate regains {1000 * facts['bounce_m_restitution_0_and_0_5']:.2f} mm with restitutions 0 and 0.5, "
            f"{1000 * facts['bounce_m_restitution_0_and_0']:.2f} mm with 0 and 0, "
            f"{1000 * facts['bounce_m_restitution_0_5_and_0_5']:.2f} mm with 0.5 and 0.5: Bullet multiplies them too, "
            "so the protocol's hand (0) times object (0.5) has none, and MuJoCo's lack of restitution changes nothing.\n")


if __name__ == "__main__":
    main()
