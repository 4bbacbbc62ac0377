"""Exceptions that carry a message a user can act on (the CLI prints it on one line, exit code 2): one
hierarchy, every class a :class:`PkmctlError`::

    PkmctlError
      KinematicsError, ScenarioError, DivergenceError, ResourceError, OutputError, SynthesisError
      IdentificationError ─ ExcitationError
      CalibrationLogError
      AnimationError, SetupError
      MissingDependencyError ─ MujocoMissingError
      RunFileError ─ ContainerError
      HardwareError ─ ProtocolError (and the drives' SdoAbortError, DriveStateError)
"""

from __future__ import annotations

__all__ = [
    "AnimationError", "CalibrationLogError", "ContainerError", "DivergenceError", "ExcitationError",
    "HardwareError", "INTERRUPTED", "IdentificationError", "KinematicsError", "MissingDependencyError",
    "MujocoMissingError", "OutputError", "PkmctlError", "ProtocolError", "ResourceError", "RunFileError",
    "ScenarioError", "SetupError", "SynthesisError"
]

INTERRUPTED = "pkmctl: interrupted; nothing was written"
"""The one line a Ctrl-C prints (exit code 130), during the imports as during a command."""


class PkmctlError(Exception):
    """Base class of every error pkmctl raises on bad input or an impossible request."""


class KinematicsError(PkmctlError, ValueError):
    """A point is unreachable or a configuration is singular; the message names it.

    Parameters
    ----------
    message : str
        What is wrong, naming the point.
    index : int, optional
        Index of the offending row when the call was on a batch of points.
    """

    def __init__(self, message: str, index: int | None = None) -> None:
        super().__init__(message)
        self.index = index


class ScenarioError(PkmctlError, ValueError):
    """A scenario key is unknown, of the wrong type or out of range; the message names the key."""


class DivergenceError(PkmctlError, RuntimeError):
    """A simulation left the valid state space; the message says when and why."""


class ResourceError(PkmctlError):
    """A request would exceed a resource limit (memory); the message gives the estimate and the limit."""


class OutputError(PkmctlError, ValueError):
    """An output would not be valid (a non-finite value where a number must be); nothing was written."""


class SynthesisError(PkmctlError, ValueError):
    """A controller design is impossible as asked (unstabilisable plant, γ below γ_min, unstable loop)."""


class IdentificationError(PkmctlError, ValueError):
    """Data cannot identify the model asked of them (rank deficiency, too few samples or peaks, no motion,
    a band without data); the message names the cause."""


class ExcitationError(IdentificationError):
    """No admissible exciting trajectory was found, or the design's inputs are invalid."""


class AnimationError(PkmctlError, ValueError):
    """An animation cannot be made as asked (format, options, a run without a reference)."""


class SetupError(PkmctlError):
    """A sweep could not start (bad address, unreachable cluster): nothing ran, resuming cannot help."""


class MissingDependencyError(PkmctlError, ImportError):
    """An optional package a feature needs is not installed; the message says how to install it."""


class MujocoMissingError(MissingDependencyError):
    """MuJoCo is not installed; the message says how to install it."""


class CalibrationLogError(PkmctlError):
    """A log cannot be calibrated from; the message names the file and the problem."""


class RunFileError(PkmctlError):
    """A file given as a run cannot be used as one; the message names the file and the problem."""


class ContainerError(RunFileError, ValueError):
    """The bytes are not a whole, valid MCAP file; the message says what does not hold."""


class HardwareError(PkmctlError):
    """The robot cannot be reached, refuses a command, or reports a fault; the message says which."""


class ProtocolError(HardwareError, ValueError):
    """A packet or a shared-memory block that cannot be read (the message says why)."""
