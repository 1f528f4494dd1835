"""MuJoCo cross-check parameters, calibrated against pybullet on synthetic grasps, and that calibration's figures."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = [
    "CALIBRATION_COMMAND",
    "CALIBRATION_SECTION",
    "MUJOCO_CALIBRATION",
    "MujocoCalibration",
    "MujocoConfig",
]

CALIBRATION_SECTION = "MuJoCo cross-check calibration"  # reports/benchmarks.md section with the full table
CALIBRATION_COMMAND = "scripts/mujoco_calibration.py"
CONES = ("pyramidal", "elliptic")


@dataclass(frozen=True)
class MujocoConfig:
    """MuJoCo's contact model for the SD cross-check; the defaults are the calibrated set.

    What each field stands in for (pybullet's behaviour was measured, see reports/benchmarks.md,
    ``CALIBRATION_SECTION``): Bullet inflates every convex hull by a 1 mm collision margin, so two hulls
    touch 2 mm apart, while MuJoCo collides the bare hulls; ``margin_m`` opens MuJoCo's contacts before
    its hulls touch (the search chose 0.9 mm, below Bullet's 2 mm, with MuJoCo's soft contacts).
    Bullet's contacts are rigid with position correction, MuJoCo's soft constraints (``solref``,
    ``solimp``: the search kept MuJoCo's default impedance and chose a 0.03 s time constant).
    Bullet multiplies the two bodies' friction (3 x 3 = 9) and restitution (0.5 x 0 = 0: restitution plays
    no part in the protocol); MuJoCo takes the larger friction of the two geoms, so ``friction`` sets both
    sides (None: the protocol's ``SimConfig`` values); with the elliptic cone the search chose Bullet's 9.
    The object body is the pybullet protocol's (``physics.config.object_body_parts``).
    """

    cone: str = "elliptic"  # friction cone: "elliptic" (exact) or "pyramidal" (MuJoCo's default)
    impratio: float = 3.0  # elliptic cone: ratio of frictional to normal constraint impedance
    margin_m: float = 0.0009  # metres: contact distance of each geom pair (MuJoCo takes the larger geom margin)
    solref: tuple[float, float] = (0.03, 1.0)  # contact time constant (s), damping ratio
    solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)  # impedance dmin, dmax, width (m): MuJoCo's default
    friction: float | None = 9.0  # sliding friction of every geom (Bullet's product 3 x 3); None: SimConfig's values
    substeps: int = 1  # MuJoCo steps per protocol time step (same simulated time)

    def __post_init__(self) -> None:
        if self.cone not in CONES:
            raise ValueError(f"mujoco cone: expected one of {CONES}, got {self.cone!r}")
        if not (self.impratio >= 1.0):
            raise ValueError(f"mujoco impratio: expected >= 1, got {self.impratio!r}")
        if not (0.0 <= self.margin_m < 0.05):
            raise ValueError(f"mujoco margin_m: expected metres in [0, 0.05), got {self.margin_m!r}")
        if len(self.solref) != 2:
            raise ValueError(f"mujoco solref: expected (time constant s, damping ratio), got {self.solref!r}")
        if len(self.solimp) != 3:
            raise ValueError(f"mujoco solimp: expected (dmin, dmax, width m), got {self.solimp!r}")
        if self.friction is not None and not (self.friction >= 0.0):
            raise ValueError(f"mujoco friction: expected >= 0 or None, got {self.friction!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"mujoco substeps: expected an integer >= 1, got {self.substeps!r}")

    def to_dict(self) -> dict:
        """JSON-ready dict with stable key names (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class MujocoCalibration:
    """What the calibration measured on its held-out synthetic grasps with the default ``MujocoConfig``.

    Agreement: both SDs on the same side of 2 cm; rates in [0, 1]. ``engine_*``: pybullet and MuJoCo on
    the same convex hand; ``protocol_*``: pybullet protocol (concave hand) vs MuJoCo; ``geometry_*``:
    pybullet protocol vs pybullet convex hand (the part no engine parameter can remove).
    """

    n_heldout: int
    engine_agreement: float
    engine_pearson_r: float
    protocol_agreement: float
    protocol_pearson_r: float
    geometry_agreement: float
    config: MujocoConfig
    mujoco_version: str = ""  # the MuJoCo the calibration ran on ("": not recorded)
    where: str = f"reports/benchmarks.md, section '{CALIBRATION_SECTION}' ({CALIBRATION_COMMAND})"

    def to_dict(self) -> dict:
        """JSON-ready dict with stable key names."""
        out = dataclasses.asdict(self)
        out["config"] = self.config.to_dict()
        return out

    def applies_to(self, config: dict | None) -> bool:
        """True when a run's recorded MuJoCo parameters (``MujocoConfig.to_dict``) are the calibrated ones."""
        return config == self.config.to_dict()


# Written from the output of CALIBRATION_COMMAND; tests check it equals reports/mujoco_calibration.json.
MUJOCO_CALIBRATION = MujocoCalibration(
    n_heldout=128, engine_agreement=0.9141, engine_pearson_r=0.8106, protocol_agreement=0.7656,
    protocol_pearson_r=0.6579, geometry_agreement=0.8203, config=MujocoConfig(), mujoco_version="4.1.0")
