"""The one error tree of vpa.

Library code raises these; the ``vpa`` command prints ``str(error)`` as one line and exits
non-zero. Messages carry the bad value and the fix.
"""

from __future__ import annotations


class VpaError(Exception):
    """Base of every error vpa raises on purpose."""


class LogReadError(VpaError):
    """An episode or MCAP file cannot be read or is not what it claims to be."""


class LogWriteError(VpaError):
    """An episode cannot be written (state misuse, refusing to overwrite, bad message)."""


class SpecError(VpaError):
    """A recorder/conversion spec or a job config is invalid (unknown key, bad value)."""


class SimError(VpaError):
    """A simulated domain was misused (unknown domain or parameter, invalid action)."""


class ConvertError(VpaError):
    """A rosbag or video cannot be converted (missing topic, unknown type, truncated)."""


class DatasetError(VpaError):
    """A dataset folder or its index is missing, stale or lacks what a job needs."""


class ModelError(VpaError):
    """A model name, preset or config is invalid, or a checkpoint does not match."""


class TrainError(VpaError):
    """A training job cannot start or continue."""


class RunMismatchError(TrainError):
    """A run directory holds a run of other settings (config or model) than the job's."""


class PlanError(VpaError):
    """No plan could be made (bad start/goal, budget exhausted, model missing parts)."""


class ReplayError(VpaError):
    """An episode or dataset cannot be replayed."""


class ClusterError(VpaError):
    """An execution backend (a local pool, Ray) cannot start, or its workers keep dying."""
