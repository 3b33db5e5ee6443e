"""Compatibility names: the store's run-folder API, now one module per concept.

:mod:`flexid.store.catalog` (stages and their files), :mod:`flexid.store.encoding` (hashing,
JSON), :mod:`flexid.store.lock`, :mod:`flexid.store.folder` (paths, staleness, status,
recovery), :mod:`flexid.store.commit` (the all-or-nothing stage output). New code imports those.
"""

from flexid.store.catalog import STAGE_FILES, UPSTREAM
from flexid.store.commit import StageOutput, stage_output
from flexid.store.encoding import (
    TEMP_GLOB,
    atomic_write_bytes,
    from_json_float,
    parameters_sha256,
    sha256_bytes,
    sha256_file,
    to_json_bytes,
)
from flexid.store.folder import (
    ARTIFACT_FORMAT,
    MANIFEST,
    PLOTS,
    STATUSES,
    RunFolder,
    StageStatus,
    stage_parameters,
    stage_status,
)
from flexid.store.lock import LOCK, RunLocked, live_lock_holder

__all__ = ["ARTIFACT_FORMAT", "LOCK", "MANIFEST", "PLOTS", "STAGE_FILES", "STATUSES", "TEMP_GLOB", "UPSTREAM",
           "RunFolder", "RunLocked", "StageOutput", "StageStatus", "atomic_write_bytes", "from_json_float",
           "live_lock_holder", "parameters_sha256", "sha256_bytes", "sha256_file", "stage_output",
           "stage_parameters", "stage_status", "to_json_bytes"]
