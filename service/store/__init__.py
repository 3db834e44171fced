"""The data folder's files that outlive requests: the artefacts workers write for each job."""

from .artefacts import ARTEFACTS, artefact_path, job_dir, write_atomic

__all__ = ["ARTEFACTS", "artefact_path", "job_dir", "write_atomic"]
