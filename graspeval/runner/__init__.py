"""Per-sample jobs, the local process pool and the resumable SQLite results store."""

from graspeval.runner.jobs import SIM_FIELDS, JobResult, SampleJob, Simulator, WorkerSpec, run_job
from graspeval.runner.execute import run_jobs
from graspeval.runner.store import STORE_NAME, ResultStore, StoreMismatchError, StoredResult

__all__ = [
    "SIM_FIELDS",
    "STORE_NAME",
    "JobResult",
    "ResultStore",
    "SampleJob",
    "Simulator",
    "StoreMismatchError",
    "StoredResult",
    "WorkerSpec",
    "run_job",
    "run_jobs",
]
