"""Dynamic identification: the IDIM by weighted least squares and optimised exciting trajectories.

:func:`identify` takes plain arrays (encoder positions, applied torques, sampling period) and a
robot; :func:`optimize_excitation` designs the trajectory that makes them informative.
"""

from pkmctl.errors import IdentificationError
from pkmctl.identify.excitation import (
    ConstraintCheck,
    ExcitationError,
    ExcitationLimits,
    ExcitationResult,
    FourierTrajectory,
    check_constraints,
    observation_condition,
    optimize_excitation,
    prior_scale,
)
from pkmctl.identify.filtering import (
    align_torque,
    filter_settings,
    joint_derivatives,
    parallel_filter,
    trajectory_bandwidth,
)
from pkmctl.identify.identification import CrossValidation, Identification, prediction_error
from pkmctl.identify.idim import identify
from pkmctl.identify.regressor import check_rank, extended_regressor, observation_matrix, parameter_names
from pkmctl.identify.settings import FilterSettings, check_settings

__all__ = [
    "ConstraintCheck", "CrossValidation", "ExcitationError", "ExcitationLimits", "ExcitationResult",
    "FilterSettings", "FourierTrajectory", "Identification", "IdentificationError", "align_torque",
    "check_constraints",
    "check_rank", "check_settings", "extended_regressor", "filter_settings", "identify", "joint_derivatives",
    "observation_condition", "observation_matrix", "optimize_excitation", "parallel_filter",
    "parameter_names", "prediction_error", "prior_scale", "trajectory_bandwidth",
]
