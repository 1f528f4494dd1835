"""MANO Fit, the paper's second baseline: fit the hand layer's parameters to the vertices RGB2UV predicted
(inverse kinematics with known correspondences: Adam, then L-BFGS; joint limits and a pose prior)."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from rich.progress import Progress
from scipy.spatial.transform import Rotation

from graspeval.assets.hands import load_topology
from graspeval.files import sha256_file
from graspeval.io.schema import read_hand_set, write_hand_set
from uvmodel.hand import batch_rodrigues
from uvmodel.hand.layer import hand_layer_for
from uvmodel.hand.limits import JointLimits, PosePrior, joint_frames, limit_excess, prior_energy
from uvmodel.uv import SynthReader

__all__ = ["FitConfig", "FitResult", "fit_hand", "run_fit"]

_PALM_JOINTS = (0, 5, 9, 13, 17)  # wrist and the four finger bases (FreiHAND order): a rigid set for the start


@dataclass(frozen=True)
class FitConfig:
    """Options of the fit. The objective per sample, minimised over the global rotation, translation, 15 finger
    axis-angles and the shape coefficients:

        E = mean_i |x_i - x_i*|^2 [mm^2] + w_prior P(pose) + w_shape |betas|^2 + w_limits L(pose) [rad^2]

    with x the layer's vertices (or its 21 joints when the prediction's topology is not the layer's), P the
    ``PosePrior`` energy, L the squared excess over the ``JointLimits``.

    adam_steps / adam_lr: the first stage; the variables are preconditioned so that one unit of any of them
        moves the hand by about 1 mm (RMS over the vertices), and adam_lr is in those units (about mm per step).
    lbfgs_steps: iterations of L-BFGS (strong Wolfe line search) after Adam.
    restarts: extra starts per sample with the finger pose and global rotation perturbed (std
        ``restart_std`` radians, drawn from ``seed``); the start with the lowest E is kept.
    """

    adam_steps: int = 200
    adam_lr: float = 0.5
    lbfgs_steps: int = 100
    w_prior: float = 0.01
    w_shape: float = 0.01
    w_limits: float = 1000.0
    restarts: int = 0
    restart_std: float = 0.3
    seed: int = 0
    limits: JointLimits = field(default_factory=JointLimits)
    prior: PosePrior = field(default_factory=PosePrior)

    def __post_init__(self) -> None:
        if min(self.adam_steps, self.lbfgs_steps, self.restarts) < 0 or self.adam_steps + self.lbfgs_steps == 0:
            raise ValueError(f"adam_steps, lbfgs_steps, restarts >= 0 and some steps expected, got {self.adam_steps}, "
                             f"{self.lbfgs_steps}, {self.restarts}")
        if min(self.w_prior, self.w_shape, self.w_limits) < 0 or not self.adam_lr > 0:
            raise ValueError("weights >= 0 and learning rates > 0 expected")


@dataclass
class FitResult:
    """The fitted hands of B samples (float64, metres, radians; the targets' frame).

    axis_angle: (B, 16, 3) MANO joint order, row 0 the global rotation; betas: (B, S); transl: (B, 3), as
    ``HandLayer.forward`` takes them. verts: (B, V, 3), joints: (B, 21, 3). residual_mm: (B,) mean distance
    between fitted and target points; rms_mm, max_mm: (B,); limit_excess: (B,) rad^2; energy: (B,) final E.
    """

    axis_angle: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    verts: np.ndarray
    joints: np.ndarray
    residual_mm: np.ndarray
    rms_mm: np.ndarray
    max_mm: np.ndarray
    limit_excess: np.ndarray
    energy: np.ndarray


def _kabsch(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotations R minimising sum |R (src - mean) - (dst - mean)|^2; src, dst (B, N, 3)."""
    a = src - src.mean(dim=1, keepdim=True)
    b = dst - dst.mean(dim=1, keepdim=True)
    u, _, vt = torch.linalg.svd(a.transpose(1, 2) @ b)
    d = torch.sign(torch.linalg.det(vt.transpose(1, 2) @ u.transpose(1, 2)))
    fix = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=1))
    return vt.transpose(1, 2) @ fix @ u.transpose(1, 2)


def _scales(layer, frames: torch.Tensor, config: FitConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Diagonal preconditioning, from the rest mesh: how far (mm RMS over the vertices, prior included) a unit of
    each variable moves the hand, so that the optimiser's variables all move it by about 1 mm per unit.

    Returns (rotation scale () rad, finger angle scales (15, 3) rad, shape scales (S,) and the orthonormal shape
    directions (S, S): betas = (z * scale) @ directions). Without it L-BFGS crawls: a fingertip joint's twist
    moves a few vertices by millimetres where the global rotation moves all of them by centimetres, and the
    open hand's shape directions are strongly correlated (singular values from 1.6 to 0.0015).
    """
    data, dt = layer.data, layer.dtype
    verts = np.asarray(data.v_template) * 1000.0
    joints = np.asarray(data.J_regressor) @ verts
    weights = np.asarray(data.weights)
    rot = np.sqrt(2.0 / 3.0 * ((verts - verts.mean(axis=0)) ** 2).sum(axis=1).mean())  # mm per radian
    parents = np.asarray(data.parents)
    below = np.eye(16, dtype=bool)  # below[j, k]: joint k is j or one of its descendants
    for k in range(1, 16):
        j = parents[k]
        while j >= 0:
            below[j, k] = True
            j = parents[j]
    stds = config.prior.stds()
    finger = np.zeros((15, 3))
    for j in range(1, 16):
        w = weights[:, below[j]].sum(axis=1)
        for a, axis in enumerate(frames[j - 1].numpy()):
            lever_sq = (np.cross(verts - joints[j], axis) ** 2).sum(axis=1)
            finger[j - 1, a] = (w * lever_sq).mean() + config.w_prior / stds[a] ** 2
    G = layer.shapedirs.reshape(-1, layer.n_shape) * 1000.0  # (3V, S) mm per unit beta
    _, sv, vt = torch.linalg.svd(G, full_matrices=False)
    shape = 1.0 / torch.sqrt(sv ** 2 / layer.n_verts + config.w_shape)
    as_t = lambda x: torch.as_tensor(x, dtype=dt)  # noqa: E731
    return as_t(1.0 / rot), as_t(1.0 / np.sqrt(finger)), shape.to(dt), vt.to(dt)


class _Problem:
    """The objective of one batch: its (preconditioned) variables, targets and the model's constants."""

    def __init__(self, layer, targets: torch.Tensor, use_verts: bool, config: FitConfig) -> None:
        self.layer, self.targets, self.use_verts, self.config = layer, targets, use_verts, config
        self.rodrigues = batch_rodrigues
        dt = layer.dtype
        lo, hi = config.limits.bounds()
        self.lo, self.hi = torch.as_tensor(lo, dtype=dt), torch.as_tensor(hi, dtype=dt)
        self.frames = torch.as_tensor(joint_frames(layer.data), dtype=dt)
        self.stds = torch.as_tensor(config.prior.stds(), dtype=dt)
        self.rot_scale, self.angle_scale, self.shape_scale, self.shape_dirs = _scales(layer, self.frames, config)
        # a rigid start: the rest hand turned onto the targets' palm (vertices skinned mainly to the wrist)
        B = targets.shape[0]
        rest = layer(torch.zeros(B, 16, 3, dtype=dt))
        if use_verts:
            anchor = torch.as_tensor(np.flatnonzero(np.asarray(layer.data.weights).argmax(axis=1) == 0))
        else:
            anchor = torch.as_tensor(_PALM_JOINTS)
        palm = lambda o: (o.verts if use_verts else o.joints)[:, anchor]  # noqa: E731
        dst = targets[:, anchor]
        self.R0 = _kabsch(palm(rest), dst)
        start = layer.forward_rotmat(torch.cat([self.R0[:, None], torch.eye(3, dtype=dt).expand(B, 15, 3, 3)], 1))
        self.u_rot = torch.zeros(B, 3, dtype=dt, requires_grad=True)
        self.u_angles = torch.zeros(B, 15, 3, dtype=dt, requires_grad=True)  # flexion, spread, twist
        self.u_shape = torch.zeros(B, layer.n_shape, dtype=dt, requires_grad=True)
        self.transl_mm = (1000.0 * (dst.mean(dim=1) - palm(start).mean(dim=1))).detach().requires_grad_(True)

    def perturb(self, generator: np.random.Generator, std: float) -> None:
        """Add N(0, std) radians to the global rotation and every finger angle."""
        with torch.no_grad():
            self.u_rot += torch.as_tensor(generator.normal(0.0, std, self.u_rot.shape)) / self.rot_scale
            self.u_angles += torch.as_tensor(generator.normal(0.0, std, self.u_angles.shape)) / self.angle_scale

    def angles(self) -> torch.Tensor:
        """(B, 15, 3) radians: flexion, spread, twist of every finger joint."""
        return self.u_angles * self.angle_scale

    def finger_axis_angle(self) -> torch.Tensor:
        """(B, 15, 3) radians, model frame (the frames are orthonormal: axis-angle = frame^T angles)."""
        return torch.einsum("jrk,bjr->bjk", self.frames, self.angles())

    def global_rotmat(self) -> torch.Tensor:
        return self.rodrigues(self.u_rot * self.rot_scale) @ self.R0

    def betas(self) -> torch.Tensor:
        return (self.u_shape * self.shape_scale) @ self.shape_dirs

    def hand(self):
        B = self.u_rot.shape[0]
        finger_rot = self.rodrigues(self.finger_axis_angle().reshape(-1, 3)).view(B, 15, 3, 3)
        rotmat = torch.cat([self.global_rotmat()[:, None], finger_rot], dim=1)
        return self.layer.forward_rotmat(rotmat, self.betas(), self.transl_mm / 1000.0)

    def energy(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(E (B,), the hand output)."""
        c = self.config
        out = self.hand()
        pts = out.verts if self.use_verts else out.joints
        data = ((pts - self.targets) * 1000.0).pow(2).sum(dim=-1).mean(dim=1)
        angles = self.angles()
        e = (data + c.w_prior * prior_energy(angles, self.stds) + c.w_shape * self.betas().pow(2).sum(dim=1)
             + c.w_limits * limit_excess(angles, self.lo, self.hi))
        return e, out

    def variables(self) -> list[torch.Tensor]:
        return [self.u_rot, self.u_angles, self.u_shape, self.transl_mm]


def _optimise(problem: _Problem, config: FitConfig) -> None:
    if config.adam_steps:
        opt = torch.optim.Adam(problem.variables(), lr=config.adam_lr)
        for _ in range(config.adam_steps):
            opt.zero_grad(set_to_none=True)
            problem.energy()[0].sum().backward()  # samples are independent: the sum's gradient is each one's
            opt.step()
    if config.lbfgs_steps:
        # one L-BFGS over the batch's sum (its curvature pairs and line search are shared by the batch)
        opt = torch.optim.LBFGS(problem.variables(), lr=1.0, max_iter=config.lbfgs_steps, history_size=20,
                                tolerance_grad=1e-10, tolerance_change=1e-14, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad(set_to_none=True)
            loss = problem.energy()[0].sum()
            loss.backward()
            return loss

        opt.step(closure)


def fit_hand(layer, targets: torch.Tensor, config: FitConfig = FitConfig(), use_verts: bool = True) -> FitResult:
    """Fit ``layer``'s parameters to target vertices (or joints) of B samples.

    Args:
        layer: a ``uvmodel.hand.HandLayer``; float64 recommended (sub-millimetre fits).
        targets: (B, V, 3) vertices of the layer's topology (``use_verts``) or (B, 21, 3) joints in the FreiHAND
            order, metres, any common frame, of the layer's dtype.
        config: the ``FitConfig``.

    Returns:
        FitResult. Deterministic: the same inputs, config and batch give the same numbers.
    """
    n = layer.n_verts if use_verts else 21
    if targets.ndim != 3 or targets.shape[1:] != (n, 3) or targets.dtype != layer.dtype:
        raise ValueError(f"targets: expected shape (B, {n}, 3) of dtype {layer.dtype}, got {tuple(targets.shape)} "
                         f"{targets.dtype}")
    B = targets.shape[0]
    reps = 1 + config.restarts
    problem = _Problem(layer, targets.repeat(reps, 1, 1), use_verts, config)
    if config.restarts:
        rng = np.random.default_rng([config.seed, 11])
        keep = [problem.u_rot.detach().clone(), problem.u_angles.detach().clone()]
        problem.perturb(rng, config.restart_std)
        with torch.no_grad():  # the first copy of every sample is the unperturbed start
            problem.u_rot[:B], problem.u_angles[:B] = keep[0][:B], keep[1][:B]
    _optimise(problem, config)
    with torch.no_grad():
        energy, out = problem.energy()
        best = energy.view(reps, B).argmin(dim=0) * B + torch.arange(B)
        pts = (out.verts if use_verts else out.joints)[best]
        dist = (pts - targets).norm(dim=-1) * 1000.0
        excess = limit_excess(problem.angles()[best], problem.lo, problem.hi)
        rot = problem.global_rotmat()[best].numpy()
    global_aa = Rotation.from_matrix(rot).as_rotvec()
    axis_angle = np.concatenate([global_aa[:, None], problem.finger_axis_angle().detach()[best].numpy()], axis=1)
    return FitResult(axis_angle, problem.betas().detach()[best].numpy(), problem.transl_mm.detach()[best].numpy() / 1000.0,
                     out.verts[best].numpy(), out.joints[best].numpy(), dist.mean(dim=1).numpy(),
                     dist.pow(2).mean(dim=1).sqrt().numpy(), dist.max(dim=1).values.numpy(), excess.numpy(),
                     energy[best].numpy())


def run_fit(pred: Path, out: Path, config: FitConfig = FitConfig(), data: Path | None = None, batch_size: int = 32,
            mano_dir: Path | None = None, hand_model: str | None = None, console=None) -> Path:
    """Body of `uvmodel fit`: RGB2UV's prediction file -> fitted schema v1 file, fit.json and the parameters.

    The hand layer is the prediction's topology (vertex correspondences), or ``hand_model`` / MANO of the same
    side with ``mano_dir`` (then the fit uses the prediction's 21 joints: no vertex correspondence).
    ``data``: the dataset folder the prediction was made on; every sample must be in it (recorded).
    """
    hs = read_hand_set(pred)
    if hs.hand_verts is None or hs.hand_model in (None, "custom"):
        raise ValueError(f"{pred}: expected hand vertices of a known hand model (a `uvmodel predict` file), got "
                         f"{'no vertices' if hs.hand_verts is None else 'hand_model ' + repr(hs.hand_model)}")
    if data is not None:
        _check_in_dataset(hs.sample_id, data, pred)
    layer = hand_layer_for(hs.hand_model, hand_model, mano_dir).to(torch.float64)
    use_verts = layer.name == hs.hand_model
    if use_verts:
        targets = hs.hand_verts.astype(np.float64)
    else:
        targets = hs.hand_joints if hs.hand_joints is not None else load_topology(hs.hand_model).joints_from_vertices(
            hs.hand_verts)
        targets = np.asarray(targets, np.float64)
    t0, parts = time.perf_counter(), []
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("fit", total=len(hs))
        for i in range(0, len(hs), batch_size):
            parts.append(fit_hand(layer, torch.as_tensor(targets[i:i + batch_size]), config, use_verts))
            bar.update(task, advance=len(parts[-1].energy))
    res = {k: np.concatenate([getattr(p, k) for p in parts]) for k in FitResult.__dataclass_fields__}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_hand_set(out, sample_id=hs.sample_id, hand_verts=res["verts"], hand_model=layer.name,
                   object_id=hs.object_id, object_pose=hs.object_pose, hand_joints=res["joints"],
                   contact=hs.contact if use_verts else None)
    np.savez_compressed(out.with_name(out.stem + "_params.npz"), sample_id=hs.sample_id, axis_angle=res["axis_angle"],
                        betas=res["betas"], transl=res["transl"])
    record = {"method": "manofit", "pred": str(pred), "pred_sha256": sha256_file(pred),
              "data": None if data is None else str(data), "hand_model": layer.name,
              "targets": "vertices" if use_verts else "joints (21; the prediction's topology is not the layer's)",
              "config": asdict(config), "batch_size": batch_size, "n_samples": len(hs),
              "prior": "zero-mean independent Gaussian on the finger joints' flexion, spread and twist angles "
                       "(uvmodel.hand.limits.PosePrior); Gaussian |betas|^2 on the shape",
              "seconds": round(time.perf_counter() - t0, 1),
              "residual_mm": {"mean": float(res["residual_mm"].mean()), "max": float(res["residual_mm"].max())},
              "samples": [{"sample_id": str(s), "residual_mm": round(float(r), 4), "rms_mm": round(float(q), 4),
                           "max_mm": round(float(m), 4), "limit_excess_rad2": float(x), "energy": float(e)}
                          for s, r, q, m, x, e in zip(hs.sample_id, res["residual_mm"], res["rms_mm"], res["max_mm"],
                                                      res["limit_excess"], res["energy"])],
              "written": time.strftime("%Y-%m-%d %H:%M:%S")}
    out.with_name("fit.json").write_text(json.dumps(record, indent=1) + "\n")
    return out


def _check_in_dataset(sample_id: np.ndarray, data: Path, pred: Path) -> None:
    """ValueError naming the first sample of ``pred`` that the dataset folder ``data`` does not hold."""
    known = {r["id"] for r in SynthReader(data).records}
    missing = [str(s) for s in sample_id if str(s) not in known]
    if missing:
        raise ValueError(f"--data: {len(missing)} samples of {pred} are not in {data} (first {missing[0]!r})")
