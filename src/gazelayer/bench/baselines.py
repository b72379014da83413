"""Straightforward formulations the benchmark judges the core against, run in the same process on
the same inputs: Eq. 2 as explicit ``scipy.sparse`` matrices (Eq. 1's pupil grid, the way
tensor-display codes build it) with its NTF iteration, the focal stack as a per-depth-layer
loop of full-frame blurs, and the accurate eye with a 2-D inverse transform per cell."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from gazelayer import layers, optics, render
from gazelayer.scene import Scene

__all__ = [
    "SPARSE_MAX_PX",
    "sparse_sampling_matrix",
    "SparseTwoLayer",
    "sparse_ntf_iteration",
    "sparse_ntf_update",
    "loop_focal_stack",
    "two_dimensional_filters",
]

#: The sparse-matrix baseline runs up to this many back pixels across: its matrices take about
#: ``12 * 4 * views * H * W`` bytes per layer (gigabytes at 720^2).
SPARSE_MAX_PX = 256


def sparse_sampling_matrix(
    out_hw: tuple[int, int], in_hw: tuple[int, int], shift_x: float, shift_y: float
) -> sp.csr_matrix:
    """The ``(H W, h w)`` float32 matrix that samples an ``in_hw`` layer bilinearly, edges clamped,
    at the retina's ``out_hw`` pixel centres shifted by ``(shift_x, shift_y)`` in normalised
    field units (``2 angle / fov`` per axis): ``grid_sample(align_corners=False,
    padding_mode="border")`` written out row by row, four weights per retinal pixel."""
    hh, ww = out_hw
    h, w = in_hw
    gy, gx = np.meshgrid(
        (2 * np.arange(hh) + 1) / hh - 1 + shift_y, (2 * np.arange(ww) + 1) / ww - 1 + shift_x, indexing="ij"
    )
    # normalised -> pixel coordinates of the input layer, clamped to its outermost pixel centres
    px = np.clip(((gx + 1) * w - 1) / 2, 0, w - 1).ravel()
    py = np.clip(((gy + 1) * h - 1) / 2, 0, h - 1).ravel()
    x0, y0 = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
    fx, fy = px - x0, py - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    rows = np.repeat(np.arange(hh * ww), 4)
    cols = np.stack([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1], axis=1).ravel()
    vals = np.stack([(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx], axis=1).ravel()
    return sp.csr_matrix((vals.astype(np.float32), (rows, cols)), shape=(hh * ww, h * w))


@dataclass(frozen=True, eq=False)
class SparseTwoLayer:
    """Eq. 2 for a focal stack as explicit sparse matrices, the way tensor-display codes build it:
    per focus distance ``n`` and pupil view ``v`` a matrix ``P1[n][v]`` (front, ``(H W, h w)``) and
    ``P2[n][v]`` (back, ``(H W, H W)``), and ``r_n = mean_v (P1 p1) * (P2 p2)`` per channel. The
    views are those of :func:`gazelayer.layers.view_side` and :func:`gazelayer.optics.pupil_offsets_m`
    (Eq. 1, the fast model :attr:`gazelayer.layers.PupilSampling.EQ1`).
    Build with :meth:`create`; patterns are numpy arrays ``(C, h, w)`` / ``(C, H, W)``."""

    front_hw: tuple[int, int]
    back_hw: tuple[int, int]
    front_mats: tuple[tuple[sp.csr_matrix, ...], ...]
    back_mats: tuple[tuple[sp.csr_matrix, ...], ...]

    @staticmethod
    def create(
        front_hw, back_hw, geometry: layers.LayerGeometry, focus_dpt: Sequence[float]
    ) -> SparseTwoLayer:
        """Matrices for the layers of ``geometry`` (distances in dpt, the field in rad across the
        back grid's width, the eye's pupil) and each focus of ``focus_dpt`` (dpt)."""
        front_hw, back_hw = tuple(int(v) for v in front_hw), tuple(int(v) for v in back_hw)
        front_dpt, back_dpt, fov_rad, pupil_m = (
            geometry.front_dpt,
            geometry.back_dpt,
            geometry.fov_rad,
            geometry.pupil_m,
        )
        fov_xy = (fov_rad, fov_rad * back_hw[0] / back_hw[1])
        fronts, backs = [], []
        for f in focus_dpt:
            side = layers.view_side(front_hw, back_hw, geometry, float(f))
            u = optics.pupil_offsets_m(side, pupil_m, dtype=torch.float64).numpy()
            mats = []
            for hw, delta in ((front_hw, front_dpt - f), (back_hw, back_dpt - f)):
                mats.append(
                    tuple(
                        sparse_sampling_matrix(
                            back_hw, hw, 2 * delta * ux / fov_xy[0], 2 * delta * uy / fov_xy[1]
                        )
                        for ux, uy in u
                    )
                )
            fronts.append(mats[0])
            backs.append(mats[1])
        return SparseTwoLayer(front_hw, back_hw, tuple(fronts), tuple(backs))

    @property
    def nnz(self) -> int:
        """Stored weights over all matrices."""
        return sum(m.nnz for group in (self.front_mats, self.back_mats) for mats in group for m in mats)

    def _cols(self, x: np.ndarray) -> np.ndarray:
        return x.reshape(x.shape[0], -1).T  # (pixels, C)

    def perceive(self, front: np.ndarray, back: np.ndarray) -> np.ndarray:
        """``(N, C, H, W)`` retinal images of ``front`` ``(C, h, w)`` and ``back`` ``(C, H, W)``."""
        f, b = self._cols(front), self._cols(back)
        out = []
        for p1s, p2s in zip(self.front_mats, self.back_mats):
            acc = np.zeros((self.back_hw[0] * self.back_hw[1], front.shape[0]), dtype=np.float32)
            for p1, p2 in zip(p1s, p2s):
                acc += (p1 @ f) * (p2 @ b)
            out.append((acc / len(p1s)).T.reshape(front.shape[0], *self.back_hw))
        return np.stack(out)

    def adjoint(self, layer: layers.Layer, fixed: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Per slice, the transpose of ``pattern of layer -> r_n`` (other layer ``fixed``) applied to
        ``y`` ``(N, C, H, W)``: ``(N, C, h, w)`` for the front, ``(N, C, H, W)`` for the back."""
        hw = self.front_hw if layer is layers.Layer.FRONT else self.back_hw
        fx = self._cols(fixed)
        out = []
        for n, (p1s, p2s) in enumerate(zip(self.front_mats, self.back_mats)):
            yn = self._cols(y[n])
            acc = np.zeros((hw[0] * hw[1], y.shape[1]), dtype=np.float32)
            for p1, p2 in zip(p1s, p2s):
                a, b = (p1, p2) if layer is layers.Layer.FRONT else (p2, p1)
                acc += a.T @ ((b @ fx) * yn)
            out.append((acc / len(p1s)).T.reshape(y.shape[1], *hw))
        return np.stack(out)


def sparse_ntf_iteration(
    model: SparseTwoLayer,
    target: np.ndarray,
    weights: np.ndarray,
    front: np.ndarray,
    back: np.ndarray,
    eps: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, float]:
    """One iteration of Eq. 4 (ratio of weighted sums, :attr:`gazelayer.decompose.Update.RATIO_OF_SUMS`)
    with the sparse model, the steps of :func:`gazelayer.decompose.ntf` with ``max_iterations=1``:
    perceive, update the front, perceive, update the back, perceive, objective. Returns
    ``(front, back, objective)``."""
    front, back, _, objective = sparse_ntf_update(
        model, target, weights, front, back, model.perceive(front, back), eps
    )
    return front, back, objective


def sparse_ntf_update(
    model: SparseTwoLayer,
    target: np.ndarray,
    weights: np.ndarray,
    front: np.ndarray,
    back: np.ndarray,
    perceived: np.ndarray,
    eps: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The iteration of :func:`sparse_ntf_iteration` from a known ``perceived`` stack (that of
    ``front, back``): update the front, perceive, update the back, perceive, objective -- what an
    iteration after the first costs. Returns ``(front, back, perceived, objective)``."""
    w4 = weights.astype(np.float32)[:, None, None, None]

    def step(layer, pattern, fixed, perceived):
        num = model.adjoint(layer, fixed, target)
        den = model.adjoint(layer, fixed, perceived)
        return np.clip(pattern * ((w4 * num).sum(0) + eps) / ((w4 * den).sum(0) + eps), 0.0, 1.0)

    front = step(layers.Layer.FRONT, front, back, perceived)
    perceived = model.perceive(front, back)
    back = step(layers.Layer.BACK, back, front, perceived)
    perceived = model.perceive(front, back)
    err = ((target.astype(np.float64) - perceived) ** 2).reshape(len(weights), -1).mean(axis=1)
    return front, back, perceived, float((weights * err).sum())


def loop_focal_stack(
    scene: Scene, focus_dpt: Sequence[float], eye: optics.EyeModel = optics.EyeModel(), layer_px: float = 0.5
) -> torch.Tensor:
    """The occlusion-aware focal stack of :func:`gazelayer.render.focal_stack` computed the
    straightforward way: for every focus distance and every depth layer (nearest first), a
    full-frame blur of the layer's premultiplied colour and coverage by the true disc
    (:func:`gazelayer.render.disc_blur`, replicate padding), composited "over" with the same
    coverage clamp. ``(N, 3, H, W)``."""
    pitch = scene.pitch_rad
    bin_dpt = layer_px * pitch / eye.pupil_m
    idx = torch.floor(scene.depth_dpt.double() / bin_dpt).long()
    out = []
    for f in focus_dpt:
        acc = torch.zeros_like(scene.color)
        trans = torch.ones_like(scene.depth_dpt)[None]
        for b in torch.unique(idx).flip(0).tolist():  # nearest (largest dpt) first
            mask = idx == b
            depth = float(scene.depth_dpt.double()[mask].mean())
            m = mask.to(scene.color.dtype)
            blurred = render.disc_blur(
                torch.cat([scene.color * m, m[None]]), eye.pupil_m * abs(depth - float(f)) / pitch
            )
            alpha = blurred[3:].clamp(0, 1)
            color = blurred[:3] * torch.where(blurred[3:] > 0, alpha / blurred[3:].clamp_min(1e-30), 0.0)
            acc = acc + trans * color
            trans = trans * (1 - alpha)
        out.append((acc / (1 - trans).clamp_min(1e-12)).clamp(0, 1))
    return torch.stack(out)


def two_dimensional_filters(model: layers.StackModel) -> layers.StackModel:
    """A copy of ``model`` (the accurate eye) whose slices take a 2-D inverse transform per cell,
    as the eye did before it took the cells row by row (one column pass per row of the pupil
    grid, :func:`gazelayer.layers.fourier.cell_rows`): the baseline of that change, the same
    values to rounding. ``model`` itself is not changed."""
    if model.sampling is not layers.PupilSampling.ACCURATE:
        raise ValueError(f"two_dimensional_filters needs the accurate eye, got {model.sampling}")
    sampler = model.sampler
    slices = tuple(
        dataclasses.replace(
            s, rows=(), relative=None if s.relative is None else dataclasses.replace(s.relative, rows=())
        )
        for s in sampler.slices
    )
    copy = dataclasses.replace(model)
    copy.__dict__["sampler"] = dataclasses.replace(
        sampler, slices=slices, workspace=layers.workspace.Workspace()
    )
    return copy
