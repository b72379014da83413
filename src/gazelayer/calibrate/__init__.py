"""Automatic calibration of a layered headset with a camera and a checkerboard (paper Sec. 3.7).

:func:`calibrate` runs the routine with any camera callable ``(layer, position_dpt, pattern) ->
image`` — a real camera through the adapter described in :mod:`gazelayer.calibrate.routine`, or
the simulated rig :class:`gazelayer.calibrate.sim.Rig` — and returns the
:class:`gazelayer.align.Calibration` that :func:`gazelayer.align.align_patterns` applies.
"""

from gazelayer.calibrate.board import Board, BoardNotFoundError, detect_corners
from gazelayer.calibrate.routine import (
    CalibrationResult,
    Camera,
    Observation,
    Pose,
    calibrate,
    camera_from_panel,
    fit_layer_model,
)

__all__ = [
    "Board",
    "BoardNotFoundError",
    "detect_corners",
    "Camera",
    "CalibrationResult",
    "Observation",
    "Pose",
    "calibrate",
    "camera_from_panel",
    "fit_layer_model",
]
