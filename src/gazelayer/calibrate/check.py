"""Checks of a recovered calibration against a simulated rig's ground truth (what the calibration tests assert).

* :func:`holdout_corner_errors`: at positions not used for fitting, how far (camera pixels) the
  fitted model (Eq. 10) puts every checkerboard corner from where the truth puts it.
* :func:`layer_alignment_errors`: after :func:`gazelayer.align.align_patterns`' warp, how far a
  pattern point shown on the back layer lands from the same point shown on the front layer, with
  both layers at the hold-out positions, as the (true) camera sees it.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from gazelayer.align import N_CHANNELS, Layer, panel_from_seen
from gazelayer.calibrate.board import Board
from gazelayer.calibrate.routine import CalibrationResult
from gazelayer.calibrate.sim import Rig

__all__ = ["holdout_positions", "holdout_corner_errors", "layer_alignment_errors", "recovered_summary"]


def _stats(err: np.ndarray) -> dict:
    return {"max": float(err.max()), "rms": float(np.sqrt((err**2).mean()))}


def holdout_positions(range_dpt, n: int = 10) -> list[float]:
    """``n`` positions (dpt) at the centres of ``n`` equal parts of ``range_dpt`` (``(lo, hi)``,
    dpt); :func:`holdout_corner_errors` checks that none of them was captured for fitting."""
    lo, hi = (float(v) for v in range_dpt)
    return [lo + (j + 0.5) / n * (hi - lo) for j in range(n)]


def holdout_corner_errors(result: CalibrationResult, rig: Rig, board: Board = Board(), n: int = 10) -> dict:
    """Per layer ``{"max", "rms"}`` (camera pixels) of the distance between the fitted model's and
    the truth's projection of every corner of ``board``, all channels, at :func:`holdout_positions`."""
    used = {(o.layer, round(o.position_dpt, 9)) for o in result.observations}
    out = {}
    for layer in Layer:
        pnl = rig.panel(layer)
        xy = board.corners(pnl.n_px)
        errs = []
        for p in holdout_positions(pnl.range_dpt, n):
            if (layer, round(p, 9)) in used:
                raise ValueError(f"hold-out position {p} dpt of the {layer.value} layer was used for fitting")
            for c in range(N_CHANNELS):
                d = result.camera_px(layer, p, xy, c) - rig.project(layer, p, xy, c)
                errs.append(np.linalg.norm(d, axis=1))
        out[layer.value] = _stats(np.concatenate(errs))
    return out


def layer_alignment_errors(
    result: CalibrationResult, rig: Rig, n: int = 10, grid: int = 11, extent: float = 0.8
) -> dict:
    """``{"max", "rms"}`` (camera pixels) of the distance between where the true rig shows a
    pattern point through the back and through the front layer, both warped by the recovered
    calibration, for a ``grid x grid`` set of reference-frame points in ``[-extent, extent]^2``, all
    channels, at the layers' :func:`holdout_positions` (paired in order)."""
    t = torch.linspace(-extent, extent, grid, dtype=torch.float64)
    gy, gx = torch.meshgrid(t, t, indexing="ij")
    ref = torch.stack([gx, gy], dim=-1).reshape(-1, 2)
    calib = result.calibration
    errs = []
    for pf, pb in zip(holdout_positions(rig.front.range_dpt, n), holdout_positions(rig.back.range_dpt, n)):
        for c in range(N_CHANNELS):
            xf = panel_from_seen(ref, calib.front, pf, c).numpy()
            xb = panel_from_seen(ref, calib.back, pb, c).numpy()
            d = rig.project(Layer.BACK, pb, xb, c) - rig.project(Layer.FRONT, pf, xf, c)
            errs.append(np.linalg.norm(d, axis=1))
    return _stats(np.concatenate(errs))


def recovered_summary(result: CalibrationResult, rig: Rig) -> dict:
    """The recovered calibration in the terms of :meth:`Rig.summary` (magnification change over
    each range, back-to-front rotation and scale of ``A_2``, ``k1`` per channel converted to
    tan-angle units with the front's reference field)."""
    calib = result.calibration
    out = {}
    for layer in Layer:
        w = calib.layer(layer)
        lo, hi = w.range_dpt
        other = lo if w.reference_dpt == hi else hi
        t = np.asarray(w.T(other))
        out[layer.value] = {
            "reference_dpt": w.reference_dpt,
            "range_dpt": [lo, hi],
            "magnification_change_pct": 100.0 * (math.sqrt(abs(np.linalg.det(t[:, :2]))) - 1.0),
        }
    a = np.asarray(calib.back.alignment)
    out["back_to_front_rotation_deg"] = math.degrees(math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))
    out["back_to_front_scale"] = math.sqrt(abs(np.linalg.det(a[:, :2])))
    half = math.tan(rig.field_rad(Layer.FRONT, rig.reference_dpt(Layer.FRONT)) / 2)
    out["k1_tan"] = [d[0] / half**2 for d in calib.front.distortion]
    return out
