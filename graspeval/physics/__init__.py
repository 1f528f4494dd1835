"""Physics: the pybullet / MuJoCo SD simulations and their cross-check (objects' convex parts: geometry.decompose)."""

from graspeval.physics.config import (
    LaunchedAwayError,
    MeshRejectedError,
    NonFiniteStateError,
    SimConfig,
    SimResult,
    SimulationError,
)
from graspeval.physics.crosscheck import CrosscheckSample, crosscheck_sample, crosscheck_summary
from graspeval.physics.mujoco_sd import simulate_mujoco
from graspeval.physics.pybullet_sd import PybulletSession, simulate_pybullet
from graspeval.physics.simulator import SDSimulator, make_simulator
from graspeval.physics.vhacd import VhacdConfig, vhacd_parts

__all__ = [
    "SimConfig",
    "SimResult",
    "SimulationError",
    "NonFiniteStateError",
    "LaunchedAwayError",
    "MeshRejectedError",
    "PybulletSession",
    "simulate_pybullet",
    "simulate_mujoco",
    "SDSimulator",
    "make_simulator",
    "CrosscheckSample",
    "crosscheck_sample",
    "crosscheck_summary",
    "VhacdConfig",
    "vhacd_parts",
]
