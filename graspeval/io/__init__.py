"""Reading, validating and writing prediction / ground-truth files (schema v1)."""

from graspeval.io.schema import (
    FILE_KINDS,
    MAX_ABS_COORD_M,
    SCHEMA_VERSION,
    HandSet,
    Problem,
    SchemaError,
    file_kind,
    read_hand_set,
    validate_arrays,
    write_hand_set,
)

__all__ = [
    "FILE_KINDS",
    "MAX_ABS_COORD_M",
    "SCHEMA_VERSION",
    "HandSet",
    "Problem",
    "SchemaError",
    "file_kind",
    "read_hand_set",
    "validate_arrays",
    "write_hand_set",
]
