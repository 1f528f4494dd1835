"""GraspVAE and Hand Only as training tasks: their samples (input map, targets, object condition), the loss
L_P + L_grad + L_V + 0.001 L_KL + L_pene (Hand Only: no L_pene, no object) and a validation pass."""

from __future__ import annotations

import functools
import zlib
from dataclasses import asdict, dataclass

import numpy as np
import torch

from graspeval.assets.hands import load_topology
from graspeval.metrics import mpjpe, mpvpe
from uvmodel.data.sdf import load_or_compute_sdf, sdf_lookup, surface_samples
from uvmodel.hand.layer import HandLayer
from uvmodel.nets.graspvae import GraspVAE, GraspVAEConfig
from uvmodel.train import losses
from uvmodel.train.pose_noise import perturb_hands
from uvmodel.uv.camera import uvd_to_xyz
from uvmodel.uv.dataset import DataConfig, HandObjectDataset, library_mesh
from uvmodel.uv.maps import coordinate_map
from uvmodel.uv.mapper import UVMapper
from uvmodel.uv.maps_file import resample_maps

__all__ = ["PENE_REGIONS", "VAEDataset", "VAETask", "VAEWeights"]

PENE_REGIONS = ("contact", "all")
_WRIST = 0


@dataclass(frozen=True)
class VAEWeights:
    """Loss weights; defaults are the paper's (Hand Only ignores ``pene``)."""

    uv: float = 1.0
    grad: float = 1.0
    verts: float = 1.0
    kl: float = 0.001
    pene: float = 1.0


@functools.lru_cache(maxsize=64)
def _object_points(object_id: str, n: int, objects: str | None) -> np.ndarray:
    """(n, 3) metres, model frame: the object's surface samples (seeded by its id, the same every call)."""
    mesh = library_mesh(objects, object_id)
    if mesh is None:
        raise ValueError(f"object_id: {object_id!r} is not in the object library")
    return surface_samples(mesh[0], mesh[1], n, zlib.crc32(object_id.encode()))[0]


class VAEDataset(torch.utils.data.Dataset):
    """Samples for GraspVAE / Hand Only from a dataset folder, in the crop camera of RGB2UV's evaluation crop.

    Input map P_hat: RGB2UV's own prediction (``maps``, from ``uvmodel predict --save-maps`` on the same
    folder; the paper's setting) or, without maps, the ground-truth map plus per-vertex Gaussian noise of
    ``noise`` (normalised units) drawn from (seed, epoch, index). With ``pose_noise`` (and no maps) the map is
    that of the true hand moved by ``uvmodel.train.pose_noise.PoseNoise`` first (its parameters from the
    reader's ``hand_params``; wrist depth and map from the moved hand), then the per-vertex noise. Each item
    (R = the maps' resolution):
    maps_in (4, R, R) P_hat and the atlas mask (5 with ``with_contact``: then the contact mask too, RGB2UV's
    predicted probability with maps, the true mask without); P (3, R, R) and M (1, R, R) targets; verts (V, 3) metres;
    K (3, 3); root_depth () true wrist depth, root_hat () the one P_hat is decoded with; object_points
    (N, 3) metres, the object's surface samples in the camera frame relative to P_hat's wrist;
    object_pose (4, 4); region (V,) bool, the contact region (with maps the predicted one, at the file's contact_threshold; else the true).
    """

    def __init__(self, reader, mapper, image_size: int, maps: dict | None = None, noise: float = 0.02,
                 n_points: int = 512, seed: int = 0, with_contact: bool = False, pose_noise=None) -> None:
        self.base = HandObjectDataset(reader, DataConfig(image_size=image_size, uv_resolution=mapper.resolution,
                                                         augment=None, texture_target=False, seed=seed),
                                      mapper=mapper)
        self.mapper, self.image_size, self.noise, self.n_points, self.seed = mapper, image_size, noise, n_points, seed
        self.with_contact, self.pose_noise, self.layer = with_contact, pose_noise, None
        if pose_noise is not None:
            if maps is not None:
                raise ValueError("pose_noise: the inputs are RGB2UV's maps; expected no pose noise with maps")
            if not hasattr(reader, "hand_params"):
                raise ValueError(f"pose_noise: the reader {type(reader).__name__} gives no hand parameters")
            self.layer = HandLayer(reader.hand_model).double()
        self.regressor = torch.as_tensor(np.array(load_topology(reader.hand_model).J_regressor[_WRIST]))
        self.epoch = 0
        self.maps, self.row, self.indices = maps, None, list(range(len(self.base)))
        if maps is not None:
            if int(maps["image_size"]) != image_size:
                raise ValueError(f"maps: made at image size {int(maps['image_size'])}; expected {image_size}")
            maps = self.maps = resample_maps(maps, mapper, reader.hand_model)  # RGB2UV's R may differ from this network's
            # the contact region at RGB2UV's own decision threshold (chosen on its validation split; older files: 0.5)
            self.threshold = float(maps.get("contact_threshold", 0.5))
            # the samples are those RGB2UV predicted (all of the folder, or a part of it)
            self.row = {str(s): i for i, s in enumerate(maps["sample_id"])}
            where = {r["id"]: i for i, r in enumerate(reader.records)}
            missing = [s for s in self.row if s not in where]
            if missing:
                raise ValueError(f"maps: {len(missing)} samples are not in the dataset folder (first {missing[0]!r})")
            self.indices = [where[s] for s in self.row]

    def __len__(self) -> int:
        return len(self.indices)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, index: int) -> dict:
        item = self.base[self.indices[index]]
        P, M = item["P"], item["M"]
        if self.maps is not None:
            r = self.row[item["sample_id"]]
            P_hat = torch.as_tensor(self.maps["uv"][r], dtype=torch.float32)
            root_hat = torch.tensor(float(self.maps["root_depth"][r]), dtype=torch.float32)
            prob = torch.as_tensor(self.maps["contact_prob"][r], dtype=torch.float32)
            region = self.mapper.map_to_mesh(prob[None].double())[0, :, 0] >= self.threshold
            contact_map = prob
        else:
            rng = np.random.default_rng([self.seed, self.epoch, int(index), 3])
            jitter = torch.as_tensor(rng.normal(0.0, self.noise, size=(1, self.mapper.n_verts, 3)))
            root_hat, region, contact_map = item["root_depth"], item["contact"], item["M_con"]
            P_in = P
            if self.pose_noise is not None:  # its own stream: the per-vertex draws stay those of no pose noise
                P_in, root_hat = self._moved_map(index, item)
            P_hat = P_in + self.mapper.mesh_to_map(jitter)[0].float()
        S = (self.image_size, self.image_size)
        with torch.no_grad():
            v_hat = uvd_to_xyz(self.mapper.map_to_mesh(P_hat[None].double()), item["K"][None].double(), S,
                               root_hat[None].double())[0]
        wrist = self.regressor @ v_hat
        pose = item["object_pose"].double()
        pts = torch.as_tensor(_object_points(item["object_id"], self.n_points, None)) @ pose[:3, :3].T + pose[:3, 3]
        maps_in = torch.cat([P_hat, M] + ([contact_map] if self.with_contact else []))
        return {"sample_id": item["sample_id"], "object_id": item["object_id"], "maps_in": maps_in,
                "P": P, "M": M, "verts": item["verts"], "joints": item["joints"], "K": item["K"],
                "root_depth": item["root_depth"], "root_hat": root_hat,
                "object_points": (pts - wrist).float(), "object_pose": item["object_pose"], "region": region,
                "contact": item["contact"]}

    def _moved_map(self, index: int, item: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(P (3, R, R), wrist depth ()) of the true hand moved by ``pose_noise``, in the item's crop camera
        (the evaluation crop: no rotation of the camera, so the labels' frame is the item's)."""
        params = self.base.reader.hand_params(self.indices[index])
        rng = np.random.default_rng([self.seed, self.epoch, int(index), 4])
        verts, joints = perturb_hands(self.layer, *(p[None] for p in params), self.pose_noise, rng)
        root = joints[:, _WRIST, 2]
        S = (self.image_size, self.image_size)
        P = coordinate_map(self.mapper, verts, item["K"][None].double(), S, root, self.base.config.uvd)
        return P[0].float(), root[0].float()


class VAETask:
    """GraspVAE (``config.conditioned``) or Hand Only as a task of the shared loop.

    Args: config: the network. weights: the loss weights. image_size: the crop side of the maps.
    pene_region: "contact" (inside test only on the contact region) or "all". mapper: the UVMapper at R.
    data: what the inputs are (maps file or noise), recorded so a resumed run must use the same.
    """

    def __init__(self, config: GraspVAEConfig, image_size: int, weights: VAEWeights = VAEWeights(),
                 pene_region: str = "contact", hand_model: str = "openhand-right", mapper=None,
                 preset: str = "", data: dict | None = None) -> None:
        if pene_region not in PENE_REGIONS:
            raise ValueError(f"pene_region: expected one of {PENE_REGIONS}, got {pene_region!r}")
        self.config, self.image_size, self.weights, self.pene_region = config, image_size, weights, pene_region
        self.kind = "graspvae" if config.conditioned else "handonly"
        self.hand_model, self.preset, self.data = hand_model, preset, dict(data or {})
        self.mapper = mapper if mapper is not None else UVMapper(hand_model, config.uv_resolution)
        self.topology = load_topology(hand_model)
        self._sdfs: dict[tuple, object] = {}

    def build_model(self) -> GraspVAE:
        return GraspVAE(self.config)

    def config_record(self) -> dict:
        return {"net": asdict(self.config), "weights": asdict(self.weights), "image_size": self.image_size,
                "pene_region": self.pene_region, "hand_model": self.hand_model, "preset": self.preset,
                "data": self.data}

    def sdf(self, object_id: str, dtype=torch.float32):
        """The object's SDF grid as tensors of ``dtype`` (computed once, cached on disk by
        ``load_or_compute_sdf``, and kept here per object and dtype)."""
        key = (object_id, dtype)
        if key not in self._sdfs:
            v, f = library_mesh(None, object_id)
            self._sdfs[key] = load_or_compute_sdf(np.asarray(v), np.asarray(f)).to_torch(dtype)
        return self._sdfs[key]

    def object_sdf_values(self, verts: torch.Tensor, object_pose: torch.Tensor, object_id: list[str],
                          region: torch.Tensor | None = None) -> torch.Tensor:
        """(B, V) metres: each sample's object's signed distance at its hand vertices (camera frame in).

        region: optional (B, V) bool: only these vertices are looked up (the contact region: what makes the
        inside test cheap); the others get +inf (outside), so a penetration loss over the region is unchanged.
        """
        if region is None:
            local = (verts - object_pose[:, None, :3, 3]) @ object_pose[:, :3, :3]  # camera -> model frame
            out = torch.empty(verts.shape[:2], dtype=verts.dtype, device=verts.device)
            for oid in sorted(set(object_id)):
                idx = [i for i, o in enumerate(object_id) if o == oid]
                out[idx] = sdf_lookup(self.sdf(oid, verts.dtype), local[idx])
            return out
        b, v = region.nonzero(as_tuple=True)
        pose = object_pose[b]
        local = ((verts[b, v] - pose[:, :3, 3])[:, None, :] @ pose[:, :3, :3])[:, 0]  # (N, 3) model frame
        names = sorted(set(object_id))
        code = torch.tensor([names.index(o) for o in object_id], device=verts.device)[b]  # object of each point
        values = torch.empty(len(b), dtype=verts.dtype, device=verts.device)
        for k, oid in enumerate(names):
            sel = (code == k).nonzero(as_tuple=True)[0]
            if len(sel):
                values = values.index_put((sel,), sdf_lookup(self.sdf(oid, verts.dtype), local[sel][None])[0])
        out = torch.full(verts.shape[:2], float("inf"), dtype=verts.dtype, device=verts.device)
        return out.index_put((b, v), values)

    def decode_verts(self, uv: torch.Tensor, K: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        return uvd_to_xyz(self.mapper.map_to_mesh(uv), K, (self.image_size, self.image_size), root)

    def loss(self, model, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        w, M = self.weights, batch["M"]
        self.mapper = self.mapper.to(batch["P"].device)
        out = model(batch["maps_in"], batch["object_points"] if self.config.conditioned else None)
        V_hat = self.decode_verts(out.uv, batch["K"], batch["root_depth"])
        parts = {"uv": losses.uv_loss(out.uv, batch["P"], M), "grad": losses.gradient_loss(out.uv, batch["P"], M),
                 "verts": losses.vertex_loss(V_hat, batch["verts"]), "kl": losses.kl_loss(out.mu, out.logvar)}
        if self.config.conditioned:
            region = batch["region"] if self.pene_region == "contact" else None
            values = self.object_sdf_values(V_hat, batch["object_pose"], list(batch["object_id"]), region)
            parts["pene"] = losses.penetration_loss(values, region)
        total = sum(getattr(w, k) * v for k, v in parts.items())
        return total, {k: float(v.detach()) for k, v in parts.items()}

    def validate(self, model, dataset) -> dict[str, float]:
        """MPJPE (absolute, root-relative, Procrustes-aligned), MPVPE in cm and the mean penetration (L_pene, all
        vertices, mm) of the decoded means (z = mu) with the wrist depth P_hat is decoded with; ``input_*`` the
        same MPJPEs of the input map P_hat itself (what the decode must improve on: a prior that denoises
        has ``mpjpe_rr_cm`` < ``input_mpjpe_rr_cm``)."""
        device = next(model.parameters()).device
        pv, iv, gv, gj, pene = [], [], [], [], []
        for batch in torch.utils.data.DataLoader(dataset, batch_size=16, shuffle=False):
            b = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            out = model(b["maps_in"], b["object_points"] if self.config.conditioned else None, sample=False)
            V = self.decode_verts(out.uv, b["K"], b["root_hat"])
            values = self.object_sdf_values(V, b["object_pose"], list(b["object_id"]))
            pene.append(float(losses.penetration_loss(values)) * len(V))
            pv.append(V.double().cpu().numpy())
            V_in = self.decode_verts(b["maps_in"][:, :3].double(), b["K"].double(), b["root_hat"].double())
            iv.append(V_in.cpu().numpy())
            gv.append(batch["verts"].double().numpy())
            gj.append(batch["joints"].double().numpy())
        pv, iv, gv, gj = np.concatenate(pv), np.concatenate(iv), np.concatenate(gv), np.concatenate(gj)
        pj, ij = self.topology.joints_from_vertices(pv), self.topology.joints_from_vertices(iv)
        rr = 100 * float(mpjpe(pj, gj, "root").mean())
        return {"mpjpe_cm": 100 * float(mpjpe(pj, gj, "none").mean()), "mpjpe_rr_cm": rr,
                "pa_mpjpe_cm": 100 * float(mpjpe(pj, gj, "procrustes").mean()),
                "mpvpe_cm": 100 * float(mpvpe(pv, gv, "none").mean()),
                "input_mpjpe_cm": 100 * float(mpjpe(ij, gj, "none").mean()),
                "input_mpjpe_rr_cm": 100 * float(mpjpe(ij, gj, "root").mean()),
                "input_pa_mpjpe_cm": 100 * float(mpjpe(ij, gj, "procrustes").mean()),
                "pene_mm": 1000 * sum(pene) / len(pv), "score": rr}
