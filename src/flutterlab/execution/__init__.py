"""Execution: run many high-fidelity runs locally or on Dask, with an embedded run store.

- :class:`RunStore`, :func:`run_key`: SQLite (WAL) store, one row per run, keyed by
  the SHA-256 of the canonical JSON of model, fingerprint, parameters and settings.
- :class:`LocalExecutor` (process pool), :class:`DaskExecutor` (distributed),
  :class:`SerialExecutor`, :func:`get_executor`; all share
  :meth:`Executor.map_runs` (skip stored runs, store as completed, retry dead workers).
"""

from .executor import (
    SCHEDULER_ENV,
    DaskExecutor,
    Executor,
    LocalExecutor,
    MapResult,
    SchedulerError,
    SerialExecutor,
    default_key,
    get_executor,
)
from .store import (
    RESULTS_REVISION,
    RunRecord,
    RunStore,
    canonical_json,
    decode_result,
    default_store_path,
    encode_result,
    engine_version,
    run_key,
)

__all__ = [
    "SCHEDULER_ENV",
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "MapResult",
    "RunRecord",
    "RunStore",
    "SchedulerError",
    "SerialExecutor",
    "canonical_json",
    "decode_result",
    "default_key",
    "encode_result",
    "get_executor",
    "run_key",
    "RESULTS_REVISION",
    "default_store_path",
    "engine_version",
]
