"""Grasp banks: synthesised grasps stored as parameters only (one npz), and the hands, joints and contact
labels rebuilt from them, so that datasets are rendered from a bank instead of synthesising grasps.

Format (``BANK_FORMAT``; numpy ``.npz`` read with ``allow_pickle=False``), N grasps, object model frame:

| key | shape, dtype | meaning |
|---|---|---|
| `format` | () str | ``BANK_FORMAT`` |
| `hand_model` | () str | the hand layer of the parameters (``openhand-right``) |
| `object_id` | (N,) str | object of the library |
| `hand_axis_angle` | (N, 16, 3) float32 | radians, row 0 the global rotation (``HandLayer`` convention) |
| `hand_betas` | (N, S) float32 | shape coefficients |
| `hand_transl` | (N, 3) float32 | metres |
| `object_pose` | (N, 4, 4) float32 | the object's pose in the grasp's frame (identity: grasps are in the object frame) |
| `gravity` | (N, 3) float32 | unit direction of gravity, object frame, under which `sd_m` was simulated |
| `pd_m`, `siv_m3`, `sd_m` | (N,) float32 | the acceptance checks' values (metres, m^3, metres) |
| `n_parts_in_contact` | (N,) int8 | hand parts (digits + palm) with a vertex within 4 mm |
| `split` | (N,) str | `train` or `val`, drawn per grasp from the bank's seed |
| `record` | () str | JSON: command, seed, synthesis options, per-object candidates, rejections, seconds |
"""

from __future__ import annotations

import json
import zlib
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from graspeval.files import atomic_write

__all__ = ["BANK_FORMAT", "BANK_KEYS", "BANK_SEED_OFFSET", "BANK_SYNTH", "bank_grasp", "bank_record", "bank_rows",
           "grasp_set_rows", "make_bank", "per_object_counts", "read_bank", "write_bank"]

BANK_FORMAT = "uvgrasp-grasp-bank-1"
# Grasps of a bank come from seed + BANK_SEED_OFFSET, which no `uvmodel synth` split uses (SPLIT_SEED_OFFSET):
# no bank grasp is a grasp of the demo split (seed 0, offset 0) nor of a synthesised train/val/test split.
BANK_SEED_OFFSET = 5_000_000
_PER_GRASP = {"object_id": (), "hand_axis_angle": (16, 3), "hand_betas": None, "hand_transl": (3,),
              "object_pose": (4, 4), "gravity": (3,), "pd_m": (), "siv_m3": (), "sd_m": (),
              "n_parts_in_contact": (), "split": ()}
BANK_KEYS = ("format", "hand_model", "record", *_PER_GRASP)
ERR_BANK = "{path}: not a grasp bank ({reason})"


def _bank_config():
    from uvmodel.data.grasps import GraspSynthConfig

    # the synthesis' own rejection rules with fewer Adam steps (150, not 250: on the benchmark's objects as many
    # candidates pass, with the same PD, SD and contact) and its speed options on; measured in
    # reports/benchmarks.md, "grasp synthesis: grasps per second"
    return replace(GraspSynthConfig(), n_steps=150, normals_refresh=10, adaptive_oversample=True)


BANK_SYNTH = _bank_config()


def grasp_set_rows(grasps, val_share: float, seed: int) -> dict[str, np.ndarray]:
    """A ``GraspSet``'s grasps as bank rows; each grasp's split drawn from (seed, object, grasp number)."""
    n = len(grasps)
    oid = grasps.object_id
    u = np.array([np.random.default_rng([seed, zlib.crc32(oid.encode()), k, 11]).random() for k in range(n)])
    checks = grasps.checks
    return {"object_id": np.array([oid] * n), "hand_axis_angle": grasps.axis_angle.astype(np.float32),
            "hand_betas": grasps.betas.astype(np.float32), "hand_transl": grasps.transl.astype(np.float32),
            "object_pose": np.repeat(np.eye(4, dtype=np.float32)[None], n, axis=0),
            "gravity": grasps.gravity.astype(np.float32),
            "pd_m": np.array([c.pd_m for c in checks], np.float32),
            "siv_m3": np.array([c.siv_m3 for c in checks], np.float32), "sd_m": grasps.sd_m.astype(np.float32),
            "n_parts_in_contact": np.array([c.n_parts_in_contact for c in checks], np.int8),
            "split": np.where(u < val_share, "val", "train")}


def write_bank(path: Path, rows: list[dict[str, np.ndarray]], record: dict, hand_model: str = "openhand-right") -> Path:
    """Concatenate per-object rows (``grasp_set_rows``) into one bank file, written atomically."""
    data = {k: np.concatenate([r[k] for r in rows]) for k in _PER_GRASP}
    data["object_id"] = data["object_id"].astype(str)
    data["split"] = data["split"].astype("<U5")
    payload = {"format": np.array(BANK_FORMAT), "hand_model": np.array(hand_model),
               "record": np.array(json.dumps(record, sort_keys=True)), **data}
    return atomic_write(Path(path), lambda p: np.savez_compressed(p, **payload))


def read_bank(path: str | Path) -> dict[str, np.ndarray]:
    """A bank's arrays (``allow_pickle=False``), checked: format, keys, per-grasp lengths and shapes.

    Raises ValueError naming the file and what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(ERR_BANK.format(path=path, reason="no such file"))
    try:
        f = np.load(path, allow_pickle=False)
        if not isinstance(f, np.lib.npyio.NpzFile):
            raise ValueError("expected an .npz archive of arrays")
        with f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ValueError(ERR_BANK.format(path=path, reason=str(exc).splitlines()[0][:200])) from None
    missing = [k for k in BANK_KEYS if k not in data]
    if missing or str(data.get("format")) != BANK_FORMAT:
        raise ValueError(ERR_BANK.format(path=path, reason=f"expected format {BANK_FORMAT!r} with keys "
                                         f"{', '.join(BANK_KEYS)}; missing {missing}, format {data.get('format')}"))
    n = len(data["object_id"])
    for key, tail in _PER_GRASP.items():
        shape = data[key].shape
        if shape[0] != n or (tail is not None and shape[1:] != tail):
            raise ValueError(ERR_BANK.format(path=path, reason=f"{key}: expected shape ({n}, "
                                             f"{', '.join(map(str, tail or ('S',)))}), got {shape}"))
    return data


def bank_rows(bank: dict[str, np.ndarray], split: str, objects: tuple[str, ...] = ()) -> np.ndarray:
    """(M,) int64 rows of ``bank`` in ``split`` ("" = every row), of ``objects`` only when given: the objects in
    turn (in order of first appearance), each object's rows in bank order, so any first n rows are balanced."""
    keep = np.ones(len(bank["object_id"]), bool) if not split else bank["split"] == split
    if objects:
        keep &= np.isin(bank["object_id"], list(objects))
    rows = np.flatnonzero(keep)
    ids = bank["object_id"][rows]
    rank = np.zeros(len(rows), np.int64)  # position of each row among its object's rows
    for oid in dict.fromkeys(ids.tolist()):
        mine = ids == oid
        rank[mine] = np.arange(int(mine.sum()))
    first = {oid: i for i, oid in reversed(list(enumerate(ids.tolist())))}
    order = np.lexsort((np.array([first[o] for o in ids.tolist()], np.int64), rank))
    return rows[order].astype(np.int64)


def bank_grasp(bank: dict[str, np.ndarray], row: int, layer, library, contact_m: float = 0.004,
               geometries: dict | None = None) -> dict:
    """Grasp ``row`` rebuilt in the object frame as a one-grasp bank dict (leading axis 1) for the renderer:
    axis_angle, betas, transl, verts, joints (the float64 hand layer of the parameters, stored float32),
    gravity, and the contact labels (hand vertices within ``contact_m`` of the object or inside it,
    graspeval's exact distance and inside test). ``geometries``: a cache of ``ObjectGeometry`` per object id."""
    from graspeval.geometry.distance import surface_distance
    from graspeval.metrics.penetration import ObjectGeometry

    if layer.dtype != torch.float64:
        raise ValueError(f"layer: expected a float64 HandLayer (the vertices of a bank are rebuilt in float64), "
                         f"got {layer.dtype}")
    pose = torch.as_tensor(bank["hand_axis_angle"][row][None], dtype=torch.float64)
    betas = torch.as_tensor(bank["hand_betas"][row][None], dtype=torch.float64)
    transl = torch.as_tensor(bank["hand_transl"][row][None], dtype=torch.float64)
    with torch.no_grad():
        out = layer(pose, betas, transl)
    obj_pose = bank["object_pose"][row].astype(np.float64)
    to_obj = np.linalg.inv(obj_pose)  # the grasp frame -> the object model frame (identity for our banks)
    verts = out.verts[0].numpy() @ to_obj[:3, :3].T + to_obj[:3, 3]
    joints = out.joints[0].numpy() @ to_obj[:3, :3].T + to_obj[:3, 3]
    oid = str(bank["object_id"][row])
    geometries = {} if geometries is None else geometries
    if oid not in geometries:
        obj = library.get(oid)
        geometries[oid] = ObjectGeometry(obj.vertices, obj.faces)
    geometry = geometries[oid]
    dist = surface_distance(verts, geometry.surface, max_distance_m=contact_m).distance
    contact = geometry.inside(verts) | (dist <= contact_m)
    f32 = lambda a: np.asarray(a, np.float32)[None]  # noqa: E731
    return {"axis_angle": f32(bank["hand_axis_angle"][row]), "betas": f32(bank["hand_betas"][row]),
            "transl": f32(bank["hand_transl"][row]), "verts": f32(verts), "joints": f32(joints),
            "gravity": f32(bank["gravity"][row]), "contact": contact[None]}


def bank_record(command: str, seed: int, config, counts: dict) -> dict:
    """The JSON record of a bank: how it was made."""
    return {"command": command, "seed": seed, "grasp_seed": seed + BANK_SEED_OFFSET, "synth": asdict(config),
            "objects": counts}


def per_object_counts(n: int, objects: tuple[str, ...]) -> dict[str, int]:
    """``n`` grasps over ``objects`` in turn: the first n % k objects get one more."""
    k = len(objects)
    return {oid: n // k + (1 if i < n % k else 0) for i, oid in enumerate(objects) if n // k + (i < n % k) > 0}


def _init_worker(seed: int, config) -> tuple:
    from graspeval.assets.objects import ObjectLibrary
    from uvmodel.hand import HandLayer

    torch.set_num_threads(1)  # grasps depend on torch's thread count: one everywhere
    return seed, config, HandLayer("openhand-right"), ObjectLibrary()


def _synth_object(state: tuple, task: tuple) -> dict:
    """One object's grasps as bank rows plus its counts (runs in a worker or in this process)."""
    from uvmodel.data.grasps import synthesize_grasps

    seed, config, layer, library = state
    oid, n, val_share = task
    grasps = synthesize_grasps(oid, n, seed + BANK_SEED_OFFSET, config, layer=layer, library=library)
    return {"rows": grasp_set_rows(grasps, val_share, seed),
            "counts": {"grasps": len(grasps), "candidates": grasps.n_candidates, "rejected": grasps.n_rejected,
                       "seconds": round(grasps.wall_s, 1)}}


def make_bank(out: Path, n: int, seed: int, objects: tuple[str, ...], *, val_share: float = 0.1, workers: int = 1,
              config=None, command: str = "", progress=None) -> Path:
    """Synthesise ``n`` grasps over ``objects`` (``per_object_counts``) with ``config`` (default ``BANK_SYNTH``)
    and write them as one bank. Each object's rows are kept in OUT.parts/<object>.npz as they finish, so an
    interrupted run resumes; the bank is written when every object is done. ``progress(object_id, counts)``."""
    from graspeval.runner.pool import Task, run_tasks

    if not 0 <= val_share < 1:
        raise ValueError(f"val_share: expected in [0, 1), got {val_share}")
    config = BANK_SYNTH if config is None else config
    out = Path(out)
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    counts = per_object_counts(n, objects)
    options = json.dumps({"n": n, "seed": seed, "val_share": val_share, "synth": asdict(config)}, sort_keys=True)
    done: dict[str, dict] = {}
    for oid in counts:
        part = parts / f"{oid}.npz"
        if part.is_file():
            with np.load(part, allow_pickle=False) as f:
                if str(f["options"]) != options:
                    raise ValueError(f"{part}: made with other options; use another --out or the same options")
                done[oid] = {"rows": {k: f[k] for k in _PER_GRASP}, "counts": json.loads(str(f["counts"]))}

    def keep(oid: str, result: dict) -> None:
        atomic_write(parts / f"{oid}.npz", lambda p: np.savez_compressed(
            p, counts=np.array(json.dumps(result["counts"])), options=np.array(options), **result["rows"]))
        done[oid] = result
        if progress:
            progress(oid, result["counts"])

    todo = [(oid, counts[oid], val_share) for oid in counts if oid not in done]
    if workers > 1 and len(todo) > 1:
        for outcome in run_tasks([Task(t[0], t) for t in todo], _synth_object, init=_init_worker,
                                 init_args=(seed, config), workers=min(workers, len(todo)), max_attempts=1):
            if not outcome.ok:
                raise RuntimeError(f"bank: {outcome.task.key} failed ({outcome.died or outcome.error}); "
                                   "rerun the same command to resume") from outcome.error
            keep(outcome.task.key, outcome.value)
    else:
        state = _init_worker(seed, config) if todo else None
        for task in todo:
            keep(task[0], _synth_object(state, task))
    record = bank_record(command, seed, config, {oid: done[oid]["counts"] for oid in counts})
    record["val_share"] = val_share
    return write_bank(out, [done[oid]["rows"] for oid in counts], record)
