"""Readers of the real benchmarks (FreiHAND, HO3D v2/v3, DexYCB) and their submission formats, numpy only."""

from graspeval.io.datasets.common import DatasetError, DatasetSplit
from graspeval.io.datasets.convert import (
    DATASETS,
    EXPORT_FORMATS,
    SUBMISSION_FORMATS,
    export_submission,
    import_dataset,
    import_submission,
    read_dataset,
)

__all__ = [
    "DATASETS",
    "EXPORT_FORMATS",
    "SUBMISSION_FORMATS",
    "DatasetError",
    "DatasetSplit",
    "export_submission",
    "import_dataset",
    "import_submission",
    "read_dataset",
]
