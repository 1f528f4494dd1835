"""The paper's losses as pure functions of tensors: L_P, L_grad, L_Mcon, L_V, L_texture (+ the root depth term)."""

from __future__ import annotations

import kornia
import torch

from uvmodel.checks import check_shape

__all__ = ["attraction_loss", "contact_bce_loss", "contact_dice_loss", "contact_loss", "gradient_loss", "kl_loss", "masked_l1", "penetration_loss", "root_loss", "ssim_loss",
           "texture_loss", "uv_loss", "vertex_loss"]


def _mean_over(mask: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """sum(value * mask) / sum(mask * channels); 0 (with a gradient path) when the mask is empty."""
    weight = mask.expand_as(value)
    return (value * weight).sum() / weight.sum().clamp(min=1.0)


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| over the masked texels and channels.

    Args:
        pred, target: (B, C, H, W) float, any unit (the loss has that unit).
        mask: (B, 1, H, W) or (1, 1, H, W) float 0/1.
    """
    check_shape("pred", pred, ("B", "C", "H", "W"))
    check_shape("target", target, tuple(pred.shape))
    check_shape("mask", mask, ("B", 1, pred.shape[2], pred.shape[3]))
    return _mean_over(mask, (pred - target).abs())


def uv_loss(P_hat: torch.Tensor, P: torch.Tensor, M: torch.Tensor) -> torch.Tensor:
    """L_P = |P - P_hat| . M: mean L1 over the hand texels of the atlas mask M.

    Args:
        P_hat, P: (B, 3, R, R) float, normalised (u, v, d). M: (B or 1, 1, R, R) float 0/1.
    """
    return masked_l1(P_hat, P, M)


def gradient_loss(P_hat: torch.Tensor, P: torch.Tensor, M: torch.Tensor) -> torch.Tensor:
    """L_grad = |grad P - grad P_hat| . M: forward differences along rows and columns, each counted
    where both texels of the difference lie in M; the two directions averaged.

    Args as ``uv_loss``.
    """
    check_shape("P_hat", P_hat, ("B", "C", "H", "W"))
    check_shape("P", P, tuple(P_hat.shape))
    check_shape("M", M, ("B", 1, P.shape[2], P.shape[3]))
    d = P_hat - P
    mx = M[..., :, 1:] * M[..., :, :-1]
    my = M[..., 1:, :] * M[..., :-1, :]
    gx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    gy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    return 0.5 * (_mean_over(mx, gx) + _mean_over(my, gy))


def contact_loss(contact_logits: torch.Tensor, M_con: torch.Tensor, M: torch.Tensor) -> torch.Tensor:
    """L_Mcon = |M_con - sigmoid(logits)|: mean L1 over the atlas texels (the paper's L1 on the mask).

    Args:
        contact_logits: (B, 1, R, R) float. M_con: (B, 1, R, R) float 0/1. M: (B or 1, 1, R, R) float 0/1.
    """
    return masked_l1(torch.sigmoid(contact_logits), M_con, M)


def contact_bce_loss(contact_logits: torch.Tensor, M_con: torch.Tensor, M: torch.Tensor,
                     pos_weight: float = 10.0) -> torch.Tensor:
    """Weighted binary cross-entropy on the contact logits, mean over the atlas texels (ours, beside the paper's L1).

    Contact texels are rare (about 0.8 % of the atlas at R 32 on our data), and L1 on the sigmoid is then
    minimised by predicting no contact anywhere; ``pos_weight`` multiplies the loss of the contact texels.

    Args:
        contact_logits: (B, 1, R, R) float. M_con: (B, 1, R, R) float 0/1. M: (B or 1, 1, R, R) float 0/1.
        pos_weight: > 0; 1 is plain BCE.
    """
    check_shape("contact_logits", contact_logits, ("B", 1, "H", "W"))
    check_shape("M_con", M_con, tuple(contact_logits.shape))
    if not pos_weight > 0:
        raise ValueError(f"pos_weight: expected > 0, got {pos_weight}")
    per_texel = torch.nn.functional.binary_cross_entropy_with_logits(
        contact_logits, M_con, pos_weight=torch.tensor(float(pos_weight), dtype=contact_logits.dtype,
                                                        device=contact_logits.device), reduction="none")
    Mb = M.expand_as(per_texel)
    return (per_texel * Mb).sum() / Mb.sum().clamp_min(1.0)


def contact_dice_loss(contact_logits: torch.Tensor, M_con: torch.Tensor, M: torch.Tensor,
                      smooth: float = 1.0) -> torch.Tensor:
    """Soft Dice loss of the contact mask (ours, beside the paper's L1): 1 - (2 |p M_con| + s) / (|p| + |M_con| + s)
    over the atlas texels of each sample (p = sigmoid(logits)), mean over the batch.

    It scores the overlap itself, so the rare contact texels weigh as much as the rest of the atlas;
    ``smooth`` (texels) keeps a sample without contact from dividing by zero (its loss is then |p| / (|p| + s)).

    Args:
        contact_logits: (B, 1, R, R) float. M_con: (B, 1, R, R) float 0/1. M: (B or 1, 1, R, R) float 0/1.
        smooth: > 0, in texels.
    """
    check_shape("contact_logits", contact_logits, ("B", 1, "H", "W"))
    check_shape("M_con", M_con, tuple(contact_logits.shape))
    if not smooth > 0:
        raise ValueError(f"smooth: expected > 0, got {smooth}")
    p = torch.sigmoid(contact_logits) * M
    t = M_con * M
    inter = (p * t).flatten(1).sum(1)
    return (1.0 - (2.0 * inter + smooth) / (p.flatten(1).sum(1) + t.flatten(1).sum(1) + smooth)).mean()


def vertex_loss(V_hat: torch.Tensor, V: torch.Tensor) -> torch.Tensor:
    """L_V = |V - V_hat|: mean L1 over vertices and coordinates, in metres.

    Args:
        V_hat, V: (B, V, 3) float, metres, camera frame.
    """
    check_shape("V_hat", V_hat, ("B", "V", 3))
    check_shape("V", V, tuple(V_hat.shape))
    return (V_hat - V).abs().mean()


def root_loss(root_hat: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """|z_root - z_root_hat|, metres: the wrist-depth head's loss (not in the paper, which does not say how
    its T^-1 gets the depth; see ``RGB2UVConfig.root``).

    Args:
        root_hat, root: (B,) float, metres.
    """
    check_shape("root_hat", root_hat, ("B",))
    check_shape("root", root, tuple(root_hat.shape))
    return (root_hat - root).abs().mean()


def ssim_loss(x: torch.Tensor, y: torch.Tensor, window: int = 11) -> torch.Tensor:
    """1 - SSIM(x, y), mean over pixels and channels (kornia's SSIM, Gaussian window, values in [0, 1]).

    Args:
        x, y: (B, C, H, W) float in [0, 1].
    """
    check_shape("x", x, ("B", "C", "H", "W"))
    check_shape("y", y, tuple(x.shape))
    return 1.0 - kornia.metrics.ssim(x, y, window, max_val=1.0).mean()


def texture_loss(rendered: torch.Tensor, image: torch.Tensor, silhouette: torch.Tensor,
                 ssim_weight: float = 10.0) -> tuple[torch.Tensor, torch.Tensor]:
    """L_texture = L_pixel + ssim_weight L_SSIM with L_pixel = |I . S_gt - I_re| and L_SSIM = 1 - SSIM(I . S_gt, I_re).

    Args:
        rendered: (B, 3, H, W) float in [0, 1], I_re: the predicted mesh with the predicted texture
            (0 off its silhouette).
        image: (B, 3, H, W) float in [0, 1], the input image I.
        silhouette: (B, 1, H, W) float 0/1, S_gt, the ground-truth hand's silhouette.

    Returns:
        (L_texture, L_pixel): L_pixel is the mean over all pixels and channels.
    """
    check_shape("rendered", rendered, ("B", 3, "H", "W"))
    check_shape("image", image, tuple(rendered.shape))
    check_shape("silhouette", silhouette, (rendered.shape[0], 1, rendered.shape[2], rendered.shape[3]))
    target = image * silhouette
    pixel = (target - rendered).abs().mean()
    return pixel + ssim_weight * ssim_loss(target, rendered), pixel


def kl_loss(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """L_KL = KL(N(mu, exp(logvar)) || N(0, I)), summed over the latent, mean over the batch.

    Args:
        mu, logvar: (B, Z) float.
    """
    check_shape("mu", mu, ("B", "Z"))
    check_shape("logvar", logvar, tuple(mu.shape))
    return (0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(dim=1)).mean()


def penetration_loss(sdf_values: torch.Tensor, region: torch.Tensor | None = None) -> torch.Tensor:
    """L_pene = mean over the hand vertices inside the object of their distance to its surface (metres).

    Per sample the mean over its inside vertices (0 when none is inside), then the mean over the batch.

    Args:
        sdf_values: (B, V) float, metres, the object's signed distance at each hand vertex (negative inside;
            e.g. ``uvmodel.data.sdf.sdf_lookup`` of the vertices in the object's frame).
        region: optional (B, V) bool: only these vertices are tested (the contact region read from the
            predicted contact mask, which is what makes the paper's inside test cheap).
    """
    check_shape("sdf_values", sdf_values, ("B", "V"))
    depth = (-sdf_values).clamp(min=0.0)
    inside = sdf_values < 0
    if region is not None:
        check_shape("region", region, tuple(sdf_values.shape))
        inside = inside & region
    w = inside.to(depth.dtype)
    return ((depth * w).sum(dim=1) / w.sum(dim=1).clamp(min=1.0)).mean()


def attraction_loss(sdf_values: torch.Tensor, region: torch.Tensor, reach_m: float) -> torch.Tensor:
    """L_attract per sample: the mean distance to the object's surface of the region's vertices that lie outside
    the object within ``reach_m`` of it (metres); 0 for a sample with none.

    Ours, not the paper's: it pulls the predicted contact region onto the surface, the hand-to-object counterpart
    of GraspTTA's contact term (which pulls the object points within 2 cm of the hand onto the hand's contact
    vertices). Beside L_pene, which pushes the inside vertices out, it keeps the fingers on the object.

    Args:
        sdf_values: (B, V) float, metres, the object's signed distance at each hand vertex (negative inside; +inf
            where it was not looked up).
        region: (B, V) bool: the vertices that should touch (the contact region).
        reach_m: metres: vertices farther than this are not pulled (a wrongly predicted contact far from the
            object does not drag the hand).

    Returns:
        (B,) float, metres.
    """
    check_shape("sdf_values", sdf_values, ("B", "V"))
    check_shape("region", region, tuple(sdf_values.shape))
    if not reach_m > 0:
        raise ValueError(f"reach_m: expected > 0 metres, got {reach_m}")
    near = region & (sdf_values > 0) & (sdf_values < reach_m)
    dist = torch.where(near, sdf_values, torch.zeros_like(sdf_values))
    return dist.sum(dim=1) / near.sum(dim=1).clamp(min=1).to(sdf_values.dtype)
