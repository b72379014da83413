"""Linear operators of the two-layer forward model (gazelayer.layers, Eq. 2), for test_operators.py:
the accurate eye (the default: cells, residual views, one-view slices) and Eq. 1's grid."""

from __future__ import annotations

import torch

from gazelayer import layers, optics

_FOV = optics.prototype().window(24).fov_rad


def _front_stack():
    back = torch.rand(3, 24, 24)
    return layers.front_operator(
        back, (3, 12, 12), layers.LayerGeometry(1.4, 0.9, _FOV), torch.tensor([0.9, 1.15, 1.4, 1.7])
    )


def _back_stack():
    front = torch.rand(3, 12, 12)
    return layers.back_operator(
        front, (3, 24, 24), layers.LayerGeometry(1.4, 0.9, _FOV), torch.tensor([0.8, 1.1, 1.4])
    )


def _front_single_nonsquare():
    back = torch.rand(2, 20, 28)
    return layers.front_operator(back, (2, 9, 14), layers.LayerGeometry(2.0, 1.2, _FOV), 1.6)


def _back_single_equal_res():
    front = torch.randn(1, 16, 16)  # any real fixed pattern: the map stays linear
    return layers.back_operator(front, (1, 16, 16), layers.LayerGeometry(0.5, 1.5, _FOV), 1.0, n_side=5)


def _front_stack_eq1():
    back = torch.rand(3, 24, 24)
    return layers.front_operator(
        back,
        (3, 12, 12),
        layers.LayerGeometry(1.4, 0.9, _FOV),
        torch.tensor([0.9, 1.15, 1.4, 1.7]),
        sampling=layers.PupilSampling.EQ1,
    )


def _back_stack_eq1_nonsquare():
    front = torch.rand(2, 9, 14)
    return layers.back_operator(
        front,
        (2, 20, 28),
        layers.LayerGeometry(2.0, 1.2, _FOV),
        torch.tensor([1.2, 1.6]),
        sampling=layers.PupilSampling.EQ1,
    )


def _back_transparent_front():
    # the fixed layer constant: the accurate eye's one-view shortcut
    return layers.back_operator(
        torch.ones(3, 12, 12), (3, 24, 24), layers.LayerGeometry(1.4, 0.9, _FOV), torch.tensor([0.7, 1.1])
    )


def _front_many_cells():
    back = torch.rand(1, 24, 24)
    return layers.front_operator(
        back, (1, 12, 12), layers.LayerGeometry(3.0, 0.5, _FOV), torch.tensor([1.6])
    )  # 6 cells per side


def _front_relative_frame():
    # focus far beyond both layers: the slices in the frame that moves with the back (relative.py)
    back = torch.rand(2, 24, 24)
    return layers.front_operator(
        back, (2, 12, 12), layers.LayerGeometry(1.6, 1.3, _FOV), torch.tensor([0.2, 1.45, 4.0])
    )


def _back_relative_frame_front_reference():
    # equal grids, focus nearer than the front: the front is the reference layer
    front = torch.rand(1, 16, 16)
    return layers.back_operator(front, (1, 16, 16), layers.LayerGeometry(1.6, 1.3, _FOV), torch.tensor([3.5]))


CASES = {
    "front_stack": _front_stack,
    "back_stack": _back_stack,
    "front_single_nonsquare": _front_single_nonsquare,
    "back_single_equal_res": _back_single_equal_res,
    "front_stack_eq1": _front_stack_eq1,
    "back_stack_eq1_nonsquare": _back_stack_eq1_nonsquare,
    "back_transparent_front": _back_transparent_front,
    "front_relative_frame": _front_relative_frame,
    "back_relative_frame_front_reference": _back_relative_frame_front_reference,
    "front_many_cells": _front_many_cells,
}
