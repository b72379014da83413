"""Gaze sources in one namespace (paper Sec. 3.1, 4): re-exports of the modules that hold them.

* :mod:`gazelayer.tracking.config`: :class:`TrackerConfig` (set-up, world camera, its rigid
  pose, the display's eye, thresholds, reordering delay), :class:`TrackerSetup`,
  :class:`DisplayEye` and :func:`load_tracker_config`;
* :mod:`gazelayer.tracking.camera`: :class:`WorldCamera` (``norm_pos`` <-> direction);
* :mod:`gazelayer.tracking.decode`: one decoder for every Pupil gaze datum (directions from the
  display's eye, :class:`EyeContext`);
* :mod:`gazelayer.tracking.intake`: the source interface, the reordering buffer and the counts;
* :mod:`gazelayer.tracking.window`: released samples -> one gaze reading per frame;
* :mod:`gazelayer.tracking.synthetic`: the scripted synthetic tracker;
* :mod:`gazelayer.tracking.replay`: Pupil Player ``gaze_positions.csv`` replay;
* :mod:`gazelayer.tracking.pupil_core`: Pupil Core's live network API.
"""

from __future__ import annotations

from gazelayer.tracking.camera import CameraModel, WorldCamera
from gazelayer.tracking.config import DisplayEye, TrackerConfig, TrackerSetup, load_tracker_config
from gazelayer.tracking.decode import (
    Decoded,
    EyeContext,
    GazeKind,
    SampleStatus,
    decode_gaze_datum,
    encode_gaze_datum,
)
from gazelayer.tracking.intake import Decision, GazeSource, Intake, Received, SourceStats
from gazelayer.tracking.replay import ReplaySource, read_gaze_positions
from gazelayer.tracking.synthetic import Fixation, ScriptedPath, SyntheticSource, scene_path, synthetic_sample
from gazelayer.tracking.window import GazeReading, GazeWindow

__all__ = [
    "CameraModel",
    "WorldCamera",
    "TrackerConfig",
    "TrackerSetup",
    "DisplayEye",
    "load_tracker_config",
    "Decoded",
    "EyeContext",
    "GazeKind",
    "SampleStatus",
    "decode_gaze_datum",
    "encode_gaze_datum",
    "Decision",
    "GazeSource",
    "Intake",
    "Received",
    "SourceStats",
    "ReplaySource",
    "read_gaze_positions",
    "Fixation",
    "ScriptedPath",
    "SyntheticSource",
    "scene_path",
    "synthetic_sample",
    "GazeReading",
    "GazeWindow",
]
