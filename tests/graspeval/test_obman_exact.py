"""Tests of the obman-exact mode against a re-implementation of obman_train's run_simulation written here.

The re-implementation follows the reference's steps literally (its order of calls, its OBJ writer, V-HACD
writing over its own input, the visual shapes it creates), so the shortcuts graspeval takes (no visual
shapes, V-HACD writing to a separate file, the hand's face list built once) must not change a bit.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
import trimesh
from sd_samples import placements, write_placements

from graspeval.physics.config import SimConfig, free_fall_distance
from graspeval.physics.objfile import write_obj_f
from graspeval.physics.obman_exact import simulate_obman_exact
from graspeval.physics.pybullet_sd import PYBULLET_LINEAR_DAMPING


def _reference_save_obj(filename, verts, faces):
    with open(filename, "w") as fp:
        for v in verts:
            fp.write("v %f %f %f\n" % (v[0], v[1], v[2]))
        for f in faces + 1:
            fp.write("f %d %d %d\n" % (f[0], f[1], f[2]))


def _reference_sd(hand_verts, hand_faces, obj_verts, obj_faces):
    """obman_train's run_simulation with process_sample's arguments (1/240 s, 35 steps, friction 3, restitution
    0 / 0.5, mass 1, V-HACD resolution 1000), V-HACD through pybullet instead of the testVHACD executable."""
    import pybullet as p

    obj_verts = np.array(obj_verts, dtype=np.float64)
    cid = p.connect(p.DIRECT)
    with tempfile.TemporaryDirectory() as tmp:
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(enableFileCaching=0, physicsClientId=cid)
        p.setPhysicsEngineParameter(numSolverIterations=150, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=1 / 240, physicsClientId=cid)
        p.setGravity(0, 9.8, 0, physicsClientId=cid)
        hand_file = os.path.join(tmp, "hand.obj")
        _reference_save_obj(hand_file, hand_verts, hand_faces)
        hand_col = p.createCollisionShape(p.GEOM_MESH, fileName=hand_file, flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                                          indices=hand_faces.flatten().tolist(), physicsClientId=cid)
        hand_vis = p.createVisualShape(p.GEOM_MESH, fileName=hand_file, rgbaColor=[0, 0, 1, 1],
                                       specularColor=[0, 0, 1], physicsClientId=cid)
        hand = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=hand_col, baseVisualShapeIndex=hand_vis,
                                 physicsClientId=cid)
        p.changeDynamics(hand, -1, lateralFriction=3, restitution=0, physicsClientId=cid)
        centre = np.mean(obj_verts, axis=0)
        obj_verts -= centre
        obj_file = os.path.join(tmp, "obj.obj")
        _reference_save_obj(obj_file, obj_verts, obj_faces)
        fd, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        try:
            p.vhacd(obj_file, obj_file, os.path.join(tmp, "log"), concavity=0.001, alpha=0.05, beta=0.0,
                    minVolumePerCH=0.0001, resolution=1000, maxNumVerticesPerCH=64, planeDownsampling=4,
                    convexhullDownsampling=4, pca=0, mode=0)
        finally:
            os.dup2(fd, 1)
            os.close(fd)
            os.close(null)
        obj_col = p.createCollisionShape(p.GEOM_MESH, fileName=obj_file, physicsClientId=cid)
        obj_vis = p.createVisualShape(p.GEOM_MESH, fileName=obj_file, rgbaColor=[1, 0, 0, 1],
                                      specularColor=[1, 0, 0], physicsClientId=cid)
        obj = p.createMultiBody(baseMass=1, basePosition=centre, baseCollisionShapeIndex=obj_col,
                                baseVisualShapeIndex=obj_vis, physicsClientId=cid)
        p.changeDynamics(obj, -1, lateralFriction=3, restitution=0.5, physicsClientId=cid)
        for _ in range(35):
            p.stepSimulation(physicsClientId=cid)
        pos_end = p.getBasePositionAndOrientation(obj, physicsClientId=cid)[0]
    p.disconnect(physicsClientId=cid)
    return float(np.linalg.norm(pos_end - centre))


def _demo_like(n: int):
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary

    ids, verts, poses, objs = placements(n, seed=3, objects=("061_foam_brick", "036_wood_block"))
    lib = ObjectLibrary()
    return verts, load_topology("openhand-right").faces, poses, [lib.get(o) for o in objs]


def test_equals_the_reference_bit_for_bit():
    verts, faces, poses, models = _demo_like(2)
    for hv, pose, model in zip(verts, poses, models):
        posed = model.vertices @ pose[:3, :3].astype(np.float64).T + pose[:3, 3].astype(np.float64)
        expected = _reference_sd(hv, faces, posed, model.faces)
        got = simulate_obman_exact(hv, faces, model.vertices, model.faces, pose)
        assert got.sd_m == expected
        assert np.allclose(got.com_start, posed.mean(axis=0), rtol=0, atol=1e-15)


def test_hull_cache_gives_the_reference_number_without_vhacd(tmp_path, monkeypatch):
    from graspeval.physics import obman_exact

    verts, faces, poses, models = _demo_like(1)
    hv, pose, model = verts[0], poses[0], models[0]
    posed = model.vertices @ pose[:3, :3].astype(np.float64).T + pose[:3, 3].astype(np.float64)
    expected = _reference_sd(hv, faces, posed, model.faces)
    first = simulate_obman_exact(hv, faces, model.vertices, model.faces, pose, cache_dir=tmp_path)
    entries = list((tmp_path / "obman-exact").iterdir())
    assert first.sd_m == expected and len(entries) == 1

    def no_vhacd(*args, **kwargs):
        raise AssertionError("V-HACD ran although its output was cached")

    monkeypatch.setattr(obman_exact, "run_vhacd_file", no_vhacd)
    assert simulate_obman_exact(hv, faces, model.vertices, model.faces, pose, cache_dir=tmp_path).sd_m == expected
    # another pose of the same object is another input file: V-HACD runs for it
    other = pose.copy()
    other[:3, :3] = other[:3, :3] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(AssertionError, match="V-HACD ran"):
        simulate_obman_exact(hv, faces, model.vertices, model.faces, other, cache_dir=tmp_path)
    monkeypatch.undo()
    entries[0].write_bytes(b"damaged")  # a damaged entry is made again, the number unchanged
    assert simulate_obman_exact(hv, faces, model.vertices, model.faces, pose, cache_dir=tmp_path).sd_m == expected


def test_unsupported_box_falls_as_bullet_damps_it():
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    plate_far = np.array([[1, 0.5, 0], [-1, 0.5, 1], [-1, 0.5, -1], [1, 0.6, 1]], np.float64)  # 0.5 m below
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.5]
    result = simulate_obman_exact(plate_far, np.array([[0, 1, 2], [0, 2, 3]]), box.vertices, box.faces, pose)
    fall = free_fall_distance(SimConfig(), PYBULLET_LINEAR_DAMPING, PYBULLET_LINEAR_DAMPING)
    assert result.sd_m == pytest.approx(fall, rel=1e-6)
    assert result.com_end[1] > result.com_start[1]  # +y is down


def test_obj_writer_rounds_to_micrometres(tmp_path):
    path = tmp_path / "m.obj"
    write_obj_f(path, np.array([[0.1234564, -2.0, 1e-7], [1, 2, 3], [0, 0, 1]]), np.array([[0, 1, 2]]))
    assert path.read_text() == "v 0.123456 -2.000000 0.000000\nv 1.000000 2.000000 3.000000\n" \
                               "v 0.000000 0.000000 1.000000\nf 1 2 3\n"


def test_refuses_the_convex_screening_hand():
    with pytest.raises(ValueError, match="concave"):
        simulate_obman_exact(np.zeros((4, 3)), np.zeros((1, 3), int), np.zeros((4, 3)), np.zeros((1, 3), int),
                             np.eye(4), SimConfig(hand_geometry="convex"))


def test_sd_run_in_obman_exact_mode(tmp_path):
    from graspeval.sd import SDRunConfig, run_sd

    ids, verts, poses, _ = placements(2, seed=3, objects=("061_foam_brick",))
    pred = write_placements(tmp_path / "pred.npz", 2, seed=3, objects=("061_foam_brick",))
    doc = run_sd(pred, tmp_path / "run", SDRunConfig(protocol="obman-exact", engines=("pybullet",), progress=False,
                                                    workers=1))
    sim = doc["protocol"]["simulation"]
    assert sim["name"] == "obman-exact" and "step for step" in sim["note"]
    assert "SD protocol obman-exact: obman_train" in (tmp_path / "run" / "report.md").read_text()
    assert doc["sd_provenance"]["comparable_to_published"] is True
    assert "is comparable to published SD" in (tmp_path / "run" / "report.md").read_text()
    assert doc["n_sim_failed"] == 0
    _, faces, _, models = _demo_like(1)
    lines = (tmp_path / "run" / "per_sample.csv").read_text().splitlines()
    col = lines[0].split(",").index("sd_cm")
    got = {row.split(",")[0]: float(row.split(",")[col]) for row in lines[1:]}
    for sid, hv, pose in zip(ids, verts, poses):
        direct = 100 * simulate_obman_exact(hv, faces, models[0].vertices, models[0].faces, pose).sd_m
        assert got[str(sid)] == pytest.approx(direct, abs=1e-9)


def test_cli_refuses_bad_protocol_options(tmp_path):
    from typer.testing import CliRunner

    from graspeval.cli import app

    pred = write_placements(tmp_path / "pred.npz", 1, seed=3, objects=("061_foam_brick",))
    runner = CliRunner()
    for args in (["evaluate", pred, "--protocol", "nope"], ["sd", pred, "--protocol", "obman-exact",
                                                            "--hand-geometry", "convex"]):
        r = runner.invoke(app, [*map(str, args), "--out", str(tmp_path / "x"), "--no-progress"])
        assert r.exit_code == 2 and "Traceback" not in r.output, (args, r.output)


def test_the_contract_sd_is_bit_equal_given_bit_identical_float64_inputs():
    """Per-sample SD is a function of its float64 inputs and of nothing else (not of the call's history, the
    process or the temporary files); what one ulp more does is measured, not asserted: reports/benchmarks.md,
    "SD chaos under float-level perturbation" (scripts/sd_chaos_study.py)."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary

    ids, verts, poses, objs = placements(3, seed=6)
    faces = load_topology("openhand-right").faces
    library = ObjectLibrary()
    for i in range(3):
        model = library.get(str(objs[i]))
        v, p = verts[i].astype(np.float64), poses[i].astype(np.float64)
        first = simulate_obman_exact(v, faces, model.vertices, model.faces, p, SimConfig()).sd_m
        other = simulate_obman_exact(v, faces, model.vertices, model.faces, poses[(i + 1) % 3].astype(np.float64),
                                     SimConfig())  # another scene in between
        again = simulate_obman_exact(v.copy(), faces.copy(), model.vertices.copy(), model.faces.copy(), p.copy(),
                                     SimConfig()).sd_m
        assert other.sd_m >= 0 and first == again  # bit for bit
