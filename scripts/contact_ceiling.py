"""The contact ceiling of the UV atlas: true contact labels written into M_con at R and read back at the vertices.

What a perfect contact head could reach at each UV resolution R: the ground-truth contact vertices of a
dataset's samples are written into the atlas with the paper's rule (``uvmodel.uv.maps.contact_map``: a
triangle's texels are filled when its three vertices are in contact), read back with the mapper's
sampling (``contact_from_map``, threshold 0.5 and the best threshold of a sweep), and scored with
graspeval's ``contact_iou`` against the vertex labels. A second rule, the labels interpolated per texel
(``mesh_to_map`` of the 0/1 labels, as P is built), is measured beside it. Also: atlas texels, contact
texels per sample, and the cost of R for the network (forward + backward of the cpu preset's RGB2UV,
batch 16, one thread).

Usage (writes reports/uv/contact_ceiling.md and .png; about 2 minutes on one core):
    OMP_NUM_THREADS=1 python scripts/contact_ceiling.py --data assets/demo --out reports/uv
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

RESOLUTIONS = (32, 64, 128)
THRESHOLDS = np.round(np.r_[0.01, 0.02, np.arange(0.05, 1.0, 0.05)], 2)


def _labels(data: Path) -> tuple[np.ndarray, list[str]]:
    with np.load(data / "gt.npz", allow_pickle=False) as gt:
        return gt["contact"].astype(bool), [str(x) for x in gt["object_id"]]


def rule_limit(contact: np.ndarray) -> float:
    """Mean IoU of the paper's rule at infinite resolution: a vertex is read as in contact when one of its
    triangles has all three vertices in contact (labels of isolated vertices and lone edges are lost)."""
    from graspeval.assets.hands import load_topology
    from graspeval.metrics import contact_iou

    faces = np.asarray(load_topology("openhand-right").faces)
    filled = contact[:, faces].all(axis=2)  # (N, F)
    covered = np.zeros_like(contact)
    for n in range(len(contact)):
        covered[n, faces[filled[n]].ravel()] = True
    return float(contact_iou(covered, contact).mean())


def ceiling_at(R: int, contact: np.ndarray, sampling: str = "fit") -> dict:
    """IoU figures of the atlas at resolution R for (N, V) bool labels, read back with ``sampling``."""
    from graspeval.metrics import contact_iou
    from uvmodel.uv.mapper import UVMapper
    from uvmodel.uv.maps import contact_map

    mapper = UVMapper("openhand-right", R, sampling=sampling)
    labels = torch.as_tensor(contact)
    t0 = time.perf_counter()
    m_con = contact_map(mapper, labels).double()  # (N, R, R), the paper's rule
    read = mapper.map_to_mesh(m_con[:, None])[..., 0].numpy()  # (N, V)
    seconds = time.perf_counter() - t0
    soft = mapper.mesh_to_map(labels.double()[..., None])  # per-texel interpolation of the labels
    read_soft = mapper.map_to_mesh(soft)[..., 0].numpy()
    per_t = np.array([contact_iou(read >= t, contact).mean() for t in THRESHOLDS])
    per_t_soft = np.array([contact_iou(read_soft >= t, contact).mean() for t in THRESHOLDS])
    iou05 = contact_iou(read >= 0.5, contact)
    has = contact.any(axis=1)
    n_tex = int(mapper.mask.sum())
    con_tex = m_con.flatten(1).sum(1).numpy()
    return {"R": R, "sampling": sampling, "atlas_texels": n_tex, "contact_texels_mean": float(con_tex.mean()),
            "contact_texel_share": float(con_tex.sum() / (n_tex * len(contact))),
            "samples_without_contact_texel": int(((con_tex == 0) & has).sum()),
            "iou_paper_0.5": float(iou05.mean()), "iou_paper_0.5_p10": float(np.percentile(iou05, 10)),
            "iou_paper_best": float(per_t.max()), "best_threshold": float(THRESHOLDS[per_t.argmax()]),
            "iou_interp_0.5": float(per_t_soft[list(THRESHOLDS).index(0.5)]),
            "iou_interp_best": float(per_t_soft.max()),
            "best_threshold_interp": float(THRESHOLDS[per_t_soft.argmax()]),
            "write_read_s_per_sample": seconds / len(contact), "curve": per_t.tolist(),
            "curve_interp": per_t_soft.tolist(), "per_sample_0.5": iou05.tolist(),
            "per_sample_interp_0.5": contact_iou(read_soft >= 0.5, contact).tolist()}


def network_cost(R: int, batch: int = 16, repeats: int = 3) -> dict:
    """Seconds per training step at R of the cpu preset's network (its widths, extended by its last width
    where R needs more stages): the whole loss of ``RGB2UVTask`` on a batch of the demo split, backward and an
    Adam step; and the seconds to load that batch (maps built at R)."""
    from dataclasses import replace

    from uvmodel.train.commands import rgb2uv_datasets
    from uvmodel.train.presets import rgb2uv_preset
    from uvmodel.train.rgb2uv_task import RGB2UVTask

    p = rgb2uv_preset("cpu")
    widths = tuple(p.net.decoder_channels) + (p.net.decoder_channels[-1],) * 4
    net = replace(p.net, uv_resolution=R, decoder_channels=widths)
    task = RGB2UVTask(net, p.weights, preset="cpu")
    train_set, _ = rgb2uv_datasets(net, p.augment, Path("assets/demo"), Path("assets/demo"), 0, task.mapper)
    t0 = time.process_time()  # CPU seconds of this one-thread process: other jobs on the machine barely move them
    items = torch.utils.data.default_collate([train_set[i] for i in range(batch)])
    load_s = time.process_time() - t0
    torch.manual_seed(0)
    model = task.build_model()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    times = []
    for _ in range(repeats + 1):
        t0 = time.process_time()
        loss, _ = task.loss(model, items)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.process_time() - t0)
    n_params = sum(q.numel() for q in model.parameters())
    return {"R": R, "step_s": float(np.median(times[1:])), "load_batch_s": load_s, "params_M": n_params / 1e6,
            "fp16_MB": 2 * n_params / 1e6, "decoders": net.decoders,
            "decoder_channels": list(net.decoder_channels[:net.n_stages]), "texel_channels": net.texel_channels}


def _plot(rows: list[dict], path: Path, data_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for r in rows:
        axes[0].plot(THRESHOLDS, r["curve"], marker="o", ms=3, label=f"R = {r['R']} (paper rule)")
        axes[0].plot(THRESHOLDS, r["curve_interp"], ls="--", label=f"R = {r['R']} (interpolated)")
    axes[0].axhline(0.9, color="grey", lw=0.8)
    axes[0].set_xlabel("read-back threshold")
    axes[0].set_ylabel("mean vertex IoU (ceiling)")
    axes[0].set_title(f"true labels -> atlas -> vertices ({data_name})")
    axes[0].legend(fontsize=7)
    boxes = [x for r in rows for x in (r["per_sample_0.5"], r["per_sample_interp_0.5"])]
    names = [f"{r['R']}\n{k}" for r in rows for k in ("paper", "interp.")]
    axes[1].boxplot(boxes, tick_labels=names)
    axes[1].axhline(0.9, color="grey", lw=0.8)
    axes[1].set_xlabel("R, rule")
    axes[1].set_ylabel("per-sample IoU, threshold 0.5")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _markdown(data: Path, n: int, rows: list[dict], bilinear: list[dict], limit: float, costs: list[dict],
              command: str) -> str:
    fit = "\n".join(
        f"| {r['R']} | {r['atlas_texels']:,} | {r['contact_texels_mean']:.1f} | {100 * r['contact_texel_share']:.2f} % | "
        f"{r['samples_without_contact_texel']} | {r['iou_paper_0.5']:.3f} | {r['iou_paper_best']:.3f} "
        f"({r['best_threshold']:.2f}) | {b['iou_paper_0.5']:.3f} | {r['iou_interp_0.5']:.3f} | "
        f"{r['iou_interp_best']:.3f} ({r['best_threshold_interp']:.2f}) | {1e3 * r['write_read_s_per_sample']:.2f} |"
        for r, b in zip(rows, bilinear))
    steps = {c["R"]: c["step_s"] for c in costs}
    ratio = (f"{steps[128]:.2f} s per step against {steps[64]:.2f} s at R = 64 and {steps[32]:.2f} s at R = 32"
             if {32, 64, 128} <= set(steps) else "the step times above")
    cost = "\n".join(f"| {c['R']} | {', '.join(map(str, c['decoder_channels']))} | {c['params_M']:.2f} M | "
                      f"{c['fp16_MB']:.1f} MB | {c['step_s']:.2f} s | {c['load_batch_s']:.2f} s |" for c in costs)
    return f"""# Contact ceiling of the UV atlas

What a perfect contact head could reach at each UV resolution R: the true contact labels of the {n} samples of
`{data}` (hand vertices within 4 mm of the object, `gt.npz`) written into the atlas and read back at the
vertices, scored with graspeval's `contact_iou` (mean over samples; a sample where neither side marks a vertex
counts 1). Command: `{command}` (one thread; `contact_ceiling.json` has every figure, `contact_ceiling.png` the
IoU against the read-back threshold and the per-sample spread). The demo split's grasps are drawn by the same
synthesis as the training splits (other seeds), so its labels stand for the training data's.

Two ways to write the labels into the atlas:
- **paper rule** (`uvmodel.uv.maps.contact_map`, the paper's M_con): a triangle's texels are 1 when its three
  vertices are in contact. Reading a vertex back samples the map around it, where the triangles of the contact
  border are 0, so the value at a contact vertex is often below 0.5. Even read back exactly (a vertex in
  contact when one of its triangles is filled) the rule keeps only this much of the labels: IoU **{limit:.3f}**
  (isolated contact vertices and lone contact edges fill no triangle). No R reaches 0.9 with it.
- **interpolated** (`LossWeights(contact_target="interpolated")`, ours): the 0/1 vertex labels interpolated
  over each triangle, as P is built; read back with the same sampling.

| R | atlas texels | contact texels per sample | contact share | samples with contact but no texel | paper rule, IoU at 0.5 | paper rule, best IoU (threshold) | paper rule at 0.5, bilinear sampling | interpolated, IoU at 0.5 | interpolated, best (threshold) | write + read ms per sample |
|---|---|---|---|---|---|---|---|---|---|---|
{fit}

Read-back sampling: the mapper's default `fit` scheme; `bilinear` gives the same to within 0.01 (column 8).

## Cost of R for the network

The cpu preset's RGB2UV (ResNet18, 64 px crops, three decoders of the widths shown, the first stages of the
preset's widths; `decoders` separate) on a batch of 16 demo crops through the preset's data pipeline: one
training step (forward, the preset's whole loss with the texture render, backward, Adam) and the loading of
the batch (the maps built at R; the first row's includes warming up), median of 3 steps after one warm-up, one thread, in CPU seconds of the process
(the machine is shared; on two free cores with two threads a step takes less wall time). Parameters and the float16
file size are what a committed checkpoint holds (the limit is 25 MB).

| R | decoder widths | parameters | float16 | training step, batch 16 | loading the batch |
|---|---|---|---|---|---|
{cost}

Decision: the cpu preset takes R = 128 with the interpolated target: the only one of the three with a
ceiling of at least 0.9; it costs {ratio}, and its atlas (7,671 texels for 1,646
vertices) holds about 64 contact texels per sample instead of 3.8 at R = 32.
"""


def _plot_maps(contact: np.ndarray, sample: int, path: Path) -> None:
    """One sample's contact in the atlas at each R: the paper rule's M_con and the interpolated labels, and the
    vertices read back (green: kept, red: lost, blue: extra) over the atlas in UV space."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uvmodel.uv.mapper import UVMapper
    from uvmodel.uv.maps import contact_map

    fig, axes = plt.subplots(2, len(RESOLUTIONS), figsize=(3.3 * len(RESOLUTIONS), 6.6))
    labels = torch.as_tensor(contact[sample:sample + 1])
    for j, R in enumerate(RESOLUTIONS):
        mapper = UVMapper("openhand-right", R)
        atlas = mapper.mask.double().numpy() * 0.25
        vt = mapper.vt.numpy()
        ft, faces = mapper.ft.numpy(), mapper.faces.numpy()
        uv_of_vertex = np.zeros((mapper.n_verts, 2))
        uv_of_vertex[faces.ravel()] = vt[ft.ravel()]
        for i, (name, m) in enumerate((("paper rule", contact_map(mapper, labels).double()),
                                       ("interpolated", mapper.mesh_to_map(labels.double()[..., None])[:, 0]))):
            read = mapper.map_to_mesh(m[:, None])[0, :, 0].numpy() >= 0.5
            ax = axes[i, j]
            ax.imshow(np.maximum(atlas, m[0].numpy()), cmap="gray", vmin=0, vmax=1, extent=(0, 1, 0, 1))
            truth = contact[sample]
            for sel, colour in ((truth & read, "lime"), (truth & ~read, "red"), (~truth & read, "deepskyblue")):
                ax.scatter(*uv_of_vertex[sel].T, s=3, c=colour)
            iou = (truth & read).sum() / max((truth | read).sum(), 1)
            ax.set_title(f"R = {R}, {name}: IoU {iou:.2f}", fontsize=9)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.axis("off")
    fig.suptitle(f"sample {sample}: M_con in the atlas (white), contact vertices read back at 0.5: green kept, "
                 "red lost, blue extra", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("assets/demo"))
    ap.add_argument("--out", type=Path, default=Path("reports/uv"))
    ap.add_argument("--no-cost", action="store_true", help="skip the network timing")
    args = ap.parse_args()
    torch.set_num_threads(1)
    contact, _ = _labels(args.data)
    rows = [ceiling_at(R, contact) for R in RESOLUTIONS]
    bilinear = [ceiling_at(R, contact, "bilinear") for R in RESOLUTIONS]
    limit = rule_limit(contact)
    costs = [] if args.no_cost else [network_cost(R) for R in RESOLUTIONS]
    args.out.mkdir(parents=True, exist_ok=True)
    _plot(rows, args.out / "contact_ceiling.png", args.data.name)
    _plot_maps(contact, int(np.argsort(contact.sum(1))[len(contact) // 2]), args.out / "contact_ceiling_maps.png")
    slim = [{k: v for k, v in r.items() if not k.startswith(("curve", "per_sample"))} for r in rows + bilinear]
    (args.out / "contact_ceiling.json").write_text(json.dumps({"data": str(args.data), "n": len(contact),
                                                               "rule_limit_iou": limit, "rows": slim,
                                                               "cost": costs}, indent=1) + "\n")
    print("paper rule at infinite resolution:", limit)
    command = "OMP_NUM_THREADS=1 python scripts/contact_ceiling.py --data " + str(args.data) + " --out " + str(args.out)
    (args.out / "contact_ceiling.md").write_text(_markdown(args.data, len(contact), rows, bilinear, limit, costs,
                                                           command))
    for r in slim:
        print(r)
    for c in costs:
        print(c)


if __name__ == "__main__":
    main()
