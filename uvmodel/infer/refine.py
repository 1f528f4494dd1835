"""`uvmodel refine`: latent grasp optimisation z* = argmin L_KL + L_pene from z_0 = En(P_hat, O), mesh from De(z* (+) O)
(the paper's objective, the default), with two named options of ours beside it: an attraction term that pulls the
contact region onto the object (``w_attract``) and a per-sample stop once nothing penetrates (``stop="clear"``)."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from rich.progress import Progress

from graspeval.files import sha256_file
from graspeval.io.schema import write_hand_set
from uvmodel.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
from uvmodel.nets.graspvae import GraspVAE, GraspVAEConfig
from uvmodel.train.graspvae_task import VAEDataset, VAETask
from uvmodel.train.losses import attraction_loss
from uvmodel.uv import SynthReader
from uvmodel.uv.maps_file import load_maps

__all__ = ["OPTIMIZERS", "REGIONS", "STOPS", "RefineConfig", "RefineResult", "load_vae", "paper_objective", "refine_batch",
           "run_refine"]

OPTIMIZERS = ("adam", "sgd", "lbfgs")
REGIONS = ("contact", "proximity", "all")
STOPS = ("tol", "clear")
TRAJECTORY_COLUMNS = ("sample_id", "step", "total", "kl", "pene_m", "deepest_m", "attract_m")


@dataclass(frozen=True)
class RefineConfig:
    """Options of the latent optimisation; defaults are the paper's (Adam, lr 1e-6, stop when the loss changes
    by less than 1e-6), with ``max_steps`` so a run always ends.

    lr: learning rate. tol: a sample stops when its loss changes by less than this between two steps.
    max_steps: at most this many steps. w_kl, w_pene: weights of L_KL and L_pene (metres).
    optimizer: "adam", "sgd" or "lbfgs" (torch's L-BFGS, one iteration with a strong-Wolfe line search per step,
        on the sum of the active samples' losses; lr is its initial step, 1 is usual). region: where the inside test runs: "contact" (the paper: the vertices the
        predicted contact mask marks), "proximity" (ours: the vertices of z_0's mesh within ``proximity_m`` of
        the object's surface or inside it, fixed for the run - the dataset's contact rule applied to the
        starting hand, for when the contact head is weak) or "all".
    proximity_m: the distance of the "proximity" region, metres (4 mm: the contact labels' rule).
    w_attract: weight of L_attract (``uvmodel.train.losses.attraction_loss``, metres), ours: the mean distance to
        the object's surface of the contact region's vertices outside it, within ``attract_reach_m``. 0 (the
        default): the paper's objective. Its vertices are the region's ("contact", "proximity"); with region
        "all", the predicted contact mask's (pulling every vertex onto the object would flatten the hand).
    attract_reach_m: metres; region vertices farther from the object are not pulled (2 cm: GraspTTA's contact
        term takes the object points within 2 cm of the hand).
    stop: "tol" (the paper's: a sample stops when its loss changes by less than ``tol``) or "clear" (ours: also
        when none of its region's vertices is inside the object, checked before every step, so a sample that
        starts clear keeps z_0; with ``w_attract`` > 0 only once its L_attract is at most ``touch_m`` as well).
    touch_m: metres; with stop "clear" and w_attract > 0, the L_attract at which a clear sample counts as
        touching (2 mm: the tighter of graspeval's contact rules).
    seed: the generator of anything random (nothing is, with these optimisers; kept for the record).
    """

    lr: float = 1e-6
    tol: float = 1e-6
    max_steps: int = 1000
    w_kl: float = 1.0
    w_pene: float = 1.0
    optimizer: str = "adam"
    region: str = "contact"
    proximity_m: float = 0.004
    w_attract: float = 0.0
    attract_reach_m: float = 0.02
    stop: str = "tol"
    touch_m: float = 0.002
    seed: int = 0

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer: expected one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.region not in REGIONS:
            raise ValueError(f"region: expected one of {', '.join(REGIONS)}, got {self.region!r}")
        if not self.proximity_m >= 0:
            raise ValueError(f"proximity_m: expected >= 0, got {self.proximity_m}")
        if self.stop not in STOPS:
            raise ValueError(f"stop: expected one of {', '.join(STOPS)}, got {self.stop!r}")
        if not (self.w_attract >= 0 and self.attract_reach_m > 0 and self.touch_m >= 0):
            raise ValueError(f"w_attract >= 0, attract_reach_m > 0, touch_m >= 0 expected, got {self.w_attract}, "
                             f"{self.attract_reach_m}, {self.touch_m}")
        if not self.lr > 0 or self.max_steps < 0 or self.tol < 0:
            raise ValueError(f"lr > 0, max_steps >= 0, tol >= 0 expected, got {self.lr}, {self.max_steps}, {self.tol}")


def paper_objective(config: RefineConfig) -> RefineConfig:
    """``config``'s optimiser (optimizer, lr, tol, max_steps, seed) on the paper's objective: L_KL + L_pene with
    weights 1 over the contact region, no attraction, the tol stop (the other options at their defaults)."""
    return RefineConfig(lr=config.lr, tol=config.tol, max_steps=config.max_steps, optimizer=config.optimizer,
                        seed=config.seed)


@dataclass
class RefineResult:
    """verts (B, V, 3) metres; steps (B,) steps each sample ran; trajectory: rows (sample, step, total, kl,
    pene_m, deepest_m, attract_m), TRAJECTORY_COLUMNS."""

    verts: np.ndarray
    steps: np.ndarray
    trajectory: list[tuple]


def load_vae(path, device: str = "cpu"):
    """(model in eval mode, task, checkpoint) of a GraspVAE or Hand Only checkpoint (weights only)."""
    ckpt = load_checkpoint(path)
    if ckpt.get("kind") not in ("graspvae", "handonly"):
        raise CheckpointError(f"{path}: expected a graspvae or handonly checkpoint, got {ckpt.get('kind')!r}")
    model = model_from_checkpoint(ckpt, path, GraspVAEConfig, GraspVAE, "VAE")
    rec, cfg = ckpt["config"]["task"], model.config
    task = VAETask(cfg, int(rec["image_size"]), hand_model=rec.get("hand_model", "openhand-right"))
    return model.to(device).eval(), task, ckpt


def refine_batch(model, task, batch: dict, config: RefineConfig, sample_ids: list[str]) -> RefineResult:
    """Optimise the latents of one batch; each sample stops on its own (its loss change < tol; with stop "clear"
    also once nothing of its region penetrates).

    Hand Only (an unconditioned model) decodes z_0 = mu without optimising: the paper's Hand Only row.
    """
    device = batch["maps_in"].device
    with torch.no_grad():  # only z is optimised: the condition and the encoder are fixed
        cond = model.condition(batch["object_points"]) if model.config.conditioned else None
        mu, _ = model.encode(batch["maps_in"], cond)
        offset = model.offset(batch["maps_in"])  # None, or P_hat's centroid (centre_input): fixed like the condition
    B = mu.shape[0]
    region = batch["region"] if config.region == "contact" else None

    def sdf_of(z, where=None):
        V = task.decode_verts(model.decode(z, cond, offset), batch["K"], batch["root_hat"])
        return V, task.object_sdf_values(V, batch["object_pose"], list(batch["object_id"]), where)

    if config.region == "proximity" and cond is not None:
        with torch.no_grad():
            region = sdf_of(mu)[1] < config.proximity_m

    touching = batch["region"] if region is None else region  # the vertices L_attract pulls onto the object

    def losses_of(z):
        V, values = sdf_of(z, region)  # with a region only its vertices are looked up (the others: +inf)
        kl = 0.5 * z.pow(2).sum(dim=1)  # KL of a point latent against N(0, I), per sample (variance term fixed)
        depth = (-values).clamp(min=0.0)
        inside = values < 0 if region is None else (values < 0) & region
        w = inside.to(depth.dtype)
        pene = (depth * w).sum(dim=1) / w.sum(dim=1).clamp(min=1.0)
        attract = (attraction_loss(values, touching, config.attract_reach_m) if config.w_attract > 0
                   else torch.zeros_like(kl))
        return V, kl, pene, (depth * w).amax(dim=1), attract

    def objective(kl, pene, attract):
        return config.w_kl * kl + config.w_pene * pene + config.w_attract * attract

    z = mu.clone().requires_grad_(cond is not None)
    active = torch.ones(B, dtype=torch.bool, device=device)
    steps = torch.zeros(B, dtype=torch.long, device=device)
    trajectory: list[tuple] = []
    if cond is None or config.max_steps == 0:
        with torch.no_grad():
            V = losses_of(z)[0]
        return RefineResult(V.double().cpu().numpy(), steps.cpu().numpy(), trajectory)
    if config.optimizer == "lbfgs":
        opt = torch.optim.LBFGS([z], lr=config.lr, max_iter=1, history_size=10, line_search_fn="strong_wolfe")
    elif config.optimizer == "adam":
        opt = torch.optim.Adam([z], lr=config.lr)
    else:
        opt = torch.optim.SGD([z], lr=config.lr)
    previous = None
    for step in range(config.max_steps + 1):
        V, kl, pene, deepest, attract = losses_of(z)
        total = objective(kl, pene, attract)
        rows = torch.stack([total, kl, pene, deepest, attract], dim=1).detach().cpu().tolist()
        trajectory += [(sample_ids[b], step, *rows[b]) for b in range(B)]
        if previous is not None:
            active &= (previous - total.detach()).abs() >= config.tol
        if config.stop == "clear":  # nothing of the region inside (and, with attraction, touching): done
            done = deepest.detach() <= 0
            if config.w_attract > 0:
                done &= attract.detach() <= config.touch_m
            active &= ~done
        if step == config.max_steps or not bool(active.any()):
            break
        previous = total.detach()
        opt.zero_grad(set_to_none=True)
        (total * active).sum().backward()  # a stopped sample gets no gradient: its z stays
        frozen = z.detach().clone()
        if config.optimizer == "lbfgs":
            mask = active.to(z.dtype)

            def closure():
                opt.zero_grad(set_to_none=True)
                _, kl_c, pene_c, _, attract_c = losses_of(z)
                value = (objective(kl_c, pene_c, attract_c) * mask).sum()
                value.backward()
                return value

            opt.step(closure)
        else:
            opt.step()
        with torch.no_grad():
            z[~active] = frozen[~active]  # Adam's momentum would move it otherwise
        steps += active.long()
    with torch.no_grad():
        V = losses_of(z.detach())[0]
    return RefineResult(V.double().cpu().numpy(), steps.cpu().numpy(), trajectory)


def run_refine(vae: Path, maps: Path, data: Path, out: Path, config: RefineConfig, batch_size: int = 32,
               device: str = "cpu", console=None) -> Path:
    """Body of `uvmodel refine`: schema v1 file + refine.json + trajectories.csv beside it."""
    torch.manual_seed(config.seed)
    model, task, ckpt = load_vae(vae, device)
    reader = SynthReader(data)
    dataset = VAEDataset(reader, task.mapper, task.image_size, maps=load_maps(maps),
                         n_points=model.config.object_points, with_contact=model.config.with_contact)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    ids, objects, poses, verts, contact, steps, rows = [], [], [], [], [], [], []
    t0 = time.perf_counter()
    with Progress(console=console, transient=True) as bar:
        job = bar.add_task("refine", total=len(dataset))
        for batch in loader:
            b = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            result = refine_batch(model, task, b, config, list(batch["sample_id"]))
            ids += list(batch["sample_id"])
            objects += list(batch["object_id"])
            poses.append(batch["object_pose"].numpy())
            verts.append(result.verts)
            contact.append(batch["region"].numpy())
            steps.append(result.steps)
            rows += result.trajectory
            bar.update(job, advance=len(batch["sample_id"]))
    verts_np = np.concatenate(verts).astype(np.float32)
    joints = task.topology.joints_from_vertices(verts_np).astype(np.float32)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_hand_set(out, sample_id=ids, hand_verts=verts_np, hand_model=reader.hand_model, object_id=objects,
                   object_pose=np.concatenate(poses).astype(np.float32), hand_joints=joints,
                   contact=np.concatenate(contact).astype(bool))
    steps_np = np.concatenate(steps)
    record = {"vae": str(vae), "vae_sha256": sha256_file(vae), "kind": ckpt["kind"], "maps": str(maps),
              "maps_sha256": sha256_file(maps), "data": str(data), "settings": asdict(config),
              "n_samples": len(ids), "seconds": round(time.perf_counter() - t0, 2),
              "steps_mean": float(steps_np.mean()), "steps_max": int(steps_np.max()),
              "optimised": bool(model.config.conditioned)}
    (out.parent / "refine.json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    with (out.parent / "trajectories.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(TRAJECTORY_COLUMNS)
        writer.writerows(rows)
    return out

