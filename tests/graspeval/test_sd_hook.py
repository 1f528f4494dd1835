"""The SD hook makes the convex hand once for both cross-check engines and gives what the engines give alone."""

from __future__ import annotations

import dataclasses

import numpy as np

import graspeval.physics.hand_parts as hand_parts_module
import graspeval.physics.mujoco_sd as mujoco_sd
import graspeval.physics.pybullet_sd as pybullet_sd
import graspeval.physics.simulator as simulator_module
from graspeval.assets.hands import load_topology
from graspeval.assets.objects import ObjectLibrary
from graspeval.io.schema import read_hand_set
from graspeval.paths import REPO_ROOT
from graspeval.physics.mujoco_sd import simulate_mujoco
from graspeval.physics.pybullet_sd import PybulletSession
from graspeval.physics.simulator import make_simulator


def test_hook_shares_the_convex_hand_and_equals_each_engine_alone(monkeypatch):
    hs = read_hand_set(REPO_ROOT / "assets" / "demo" / "pred_medium.npz")
    faces = load_topology(hs.hand_model).faces
    library = ObjectLibrary()
    sim = make_simulator(hs.hand_model)
    convex = dataclasses.replace(sim.config, hand_geometry="convex")
    calls = []
    real = hand_parts_module.hand_convex_parts

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    for i in (0, 17, 58):
        model = library.get(str(hs.object_id[i]))
        verts, pose = np.asarray(hs.hand_verts[i], np.float64), np.asarray(hs.object_pose[i], np.float64)
        parts, com = model.convex_parts(), np.asarray(model.vertices, np.float64).mean(axis=0)
        with PybulletSession(sim.config) as protocol, PybulletSession(convex) as alone:
            want = {"sd_cm": protocol.simulate(verts, faces, parts, pose, object_com=com).sd_m,
                    "sd_convex_hand_cm": alone.simulate(verts, faces, parts, pose, object_com=com,
                                                        hand_labels=sim.hand_labels).sd_m,
                    "sd_mujoco_cm": simulate_mujoco(verts, faces, parts, pose, convex, object_com=com,
                                                    hand_labels=sim.hand_labels).sd_m}
        with monkeypatch.context() as m:
            for module in (hand_parts_module, pybullet_sd, mujoco_sd, simulator_module):
                m.setattr(module, "hand_convex_parts", counting)
            calls.clear()
            got = sim(verts, faces, model, pose)
        assert len(calls) == 1, "the hook should make the convex hand once per sample"
        assert got["sim_error"] is None
        for key, value in want.items():
            assert got[key] == 100.0 * value, key  # bit for bit
