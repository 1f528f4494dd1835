"""Synthetic hand-object data: object SDFs, grasp synthesis, grasp banks, rendered scenes and the `uvmodel synth`
dataset."""

from uvmodel.data.bank import BANK_FORMAT, BANK_SYNTH, make_bank, read_bank, write_bank
from uvmodel.data.grasp_checks import GraspCheck, SDSimulator, check_grasps, gravity_frame
from uvmodel.data.grasps import GraspSet, GraspSynthConfig, synthesize_grasps
from uvmodel.data.hand_regions import PART_NAMES, HandRegions, PoseBasis, hand_regions, pose_basis
from uvmodel.data.sdf import SDFConfig, SDFGrid, compute_sdf_grid, load_or_compute_sdf, sdf_lookup

__all__ = [
    "BANK_FORMAT",
    "BANK_SYNTH",
    "GraspCheck",
    "GraspSet",
    "GraspSynthConfig",
    "HandRegions",
    "PART_NAMES",
    "PoseBasis",
    "SDFConfig",
    "SDFGrid",
    "SDSimulator",
    "check_grasps",
    "compute_sdf_grid",
    "gravity_frame",
    "hand_regions",
    "load_or_compute_sdf",
    "make_bank",
    "pose_basis",
    "read_bank",
    "sdf_lookup",
    "synthesize_grasps",
    "write_bank",
]
