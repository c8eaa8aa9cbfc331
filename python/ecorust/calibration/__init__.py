"""Human-driver calibration: IDM parameters per vehicle class from trajectory data.

``ecorust calibrate-idm`` = :func:`~ecorust.calibration.trajectories.build_observations` →
:func:`~ecorust.calibration.model.calibrate_idm` (hierarchical Bayesian model, numpyro NUTS) →
:func:`~ecorust.calibration.files.write_idm_params` (the simulator's ``idm_params`` files).
"""

from __future__ import annotations

from ecorust.calibration.files import CLASS_FILES, write_idm_params
from ecorust.calibration.idm import IDM_PARAMETERS, IDMParameters, idm_acceleration, simulate_following
from ecorust.calibration.model import CalibrationConfig, IDMPosterior, calibrate_idm
from ecorust.calibration.trajectories import (
    CITYSIM_COLUMNS,
    PAIR_COLUMNS,
    Observations,
    build_observations,
    convert_citysim,
)

__all__ = [
    "CITYSIM_COLUMNS",
    "CLASS_FILES",
    "IDM_PARAMETERS",
    "PAIR_COLUMNS",
    "CalibrationConfig",
    "IDMParameters",
    "IDMPosterior",
    "Observations",
    "build_observations",
    "calibrate_idm",
    "convert_citysim",
    "idm_acceleration",
    "simulate_following",
    "write_idm_params",
]
