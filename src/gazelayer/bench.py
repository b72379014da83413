"""Benchmarks of the numerical core against naive baselines and the memory-bandwidth floor (issue 10).

Every case times one operation of the pipeline (paper Fig. 2) on the same inputs as

* ``ms``: the project's implementation (median over ``repeats`` runs after a warm-up, with
  ``torch.cuda.synchronize`` around each run on CUDA);
* ``baseline_ms``: a straightforward formulation run in the same process on the same inputs:

  - Eq. 2 (``perceive``, one NTF iteration): the explicit sparse-matrix formulation of
    tensor-display codes, one ``scipy.sparse`` matrix per pupil view and layer (bilinear weights,
    clamped edges; :class:`SparseTwoLayer`), matrices built once outside the timed region. It is
    Eq. 1's pupil grid, so ``max_abs_diff`` compares it with the project's Eq. 1 model
    (:attr:`gazelayer.layers.PupilSampling.EQ1`); ``ms`` is the accurate eye (the default,
    issue 13) and the note gives the Eq. 1 model's time in the same run: what accuracy costs;
  - Eq. 6 (panel-aligned closed form): ``m`` Jacobi iterations of Eq. 5, one FFT blur per step
    (:func:`gazelayer.panel_aligned.panel_aligned_iterate`);
  - focal-stack rendering: a per-focus, per-depth-layer loop of full-frame blurs by the true disc
    (:func:`loop_focal_stack`);
  - alignment and whole frames: none (``None``);

* ``floor_ms`` (issue 19): the bytes the algorithm must touch, at the copy bandwidth measured in
  the same run (:func:`copy_bandwidth`: a ``copy_`` between two buffers larger than the caches).
  For the two-layer model the bytes are counted per pupil view and slice (:func:`pass_bytes`):
  a forward pass reads both layers' views and writes the retinal image (3 images), an adjoint
  pass for ``G`` stacks reads the fixed layer's view and ``G`` retinal images and writes ``G``
  sums (``1 + 2 G``); one NTF iteration is 2 forward passes and two adjoint passes of 2 stacks
  (numerator and denominator), 16 images per view and slice, and its start one forward pass. Rendering reads the scene (colour
  and depth) and writes each slice; the closed form and the alignment read their inputs and
  write their outputs once; whole frames and the time to a target add up the passes they made.
  ``ms / floor_ms`` is the "x floor" column: 1 would be an algorithm as fast as memory allows.

The scene is synthetic and deterministic (:func:`bench_scene`: seeded noise texture on a slanted
wall with a nearer square), at the prototype's angular pitch (a ``size`` pixel window of the
46 deg field), so that the number of depth layers and pupil views does not depend on ``size``.
Geometry: a layered volume 1.0-1.3 dpt (four slices 0.1 dpt apart), a panel-aligned volume
1.0-1.2 dpt, a varifocal focus at 1.5 dpt; front panel at half the back's resolution.

``time_to_target`` (issue 19) is what the user waits for after a gaze jump to another depth: the
wall-clock time from the new target (the planner's plan, then :func:`gazelayer.planner.steps`,
exactly what the runtime's worker runs) to (a) the first pattern for it and (b) the first
pattern whose PSNR is within 1 dB of the converged one, each plus one alignment (the
presenter's warp). PSNR: the patterns seen by the judging eye (the accurate eye's 0.5 px cells)
against the plan's focal stack, weighted by its slice weights (Eq. 3 as a mean squared error).
The converged pattern is the better (under the judging eye) of the paper's decomposition
(transparent start; the closed form for the panel-aligned mode) and the same from the closed form
with over-relaxed updates, with momentum and with the line search, each run to a relative change of 1e-4 (at most 100 iterations,
:func:`converged_patterns`). Layered targets
are timed for every :class:`gazelayer.planner.LayeredStart`, cold and with the previous target's
converged patterns as the warm start, after a small move (0.12 dpt) and after a jump (0.5 dpt),
on the benchmark scene (whose noise wall the varifocal image already fits within 1 dB) and on
:func:`bench_planes_scene` (``planes/``: two planes at the volume's ends, where it does not);
the paper's start (transparent) runs the paper's NTF (:meth:`gazelayer.planner.NTFSettings.paper`,
the baseline), every other start the default NTF. Beside them, on both scenes:
coarse-to-fine (``-coarse``: :attr:`gazelayer.planner.NTFSettings.coarse_iterations` 10) from the
paper's start and from the default one, and from the default start momentum without the line
search (``-no-line-search``) and the over-relaxed updates alone (``-plain``: neither momentum
nor the line search, the default before the depth split).
``detail`` keeps every step's time and PSNR, and the PSNR of the last step shown within 1 s
(``psnr_at_1s_db``, alignment included).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from gazelayer import align, decompose, displays, layers, optics, panel_aligned, planner, render
from gazelayer.focus import Mode, ViewVolume
from gazelayer.scene import Scene
from gazelayer.timing import sync, time_ms

__all__ = [
    "CASES",
    "SPARSE_MAX_PX",
    "CaseResult",
    "BenchReport",
    "time_ms",
    "copy_bandwidth",
    "floor_ms",
    "pass_bytes",
    "ntf_bytes",
    "render_bytes",
    "TargetRun",
    "Reference",
    "time_to_target",
    "bench_scene",
    "bench_planes_scene",
    "bench_calibration",
    "sparse_sampling_matrix",
    "SparseTwoLayer",
    "sparse_ntf_iteration",
    "sparse_ntf_update",
    "loop_focal_stack",
    "run_bench",
]

#: The cases, in the order they run.
CASES = (
    "focal_stack",
    "perceive",
    "ntf_iteration",
    "panel_aligned",
    "align",
    "frame_varifocal",
    "frame_panel_aligned",
    "frame_layered",
    "time_to_target",
)
#: The sparse-matrix baseline runs up to this many back pixels across: its matrices take about
#: ``12 * 4 * views * H * W`` bytes per layer (gigabytes at 720^2).
SPARSE_MAX_PX = 256

_BYTES = 4  # float32
_LAYERED = (1.3, 1.0)  # near, far (dpt): half-width 0.15 dpt -> layered mode
_PANEL_ALIGNED = (1.2, 1.0)  # half-width 0.1 dpt -> panel-aligned mode
_VARIFOCAL_DPT = 1.5
_STACK_SPACING_DPT = 0.1
_BANDWIDTH_BYTES = 1 << 27  # copy buffers of 64 MiB each: larger than the caches
#: the previous targets of ``time_to_target``: the layered volume moved by these (dpt)
_MOVES_DPT = {"small": -0.12, "jump": 0.5}
_CONVERGED = planner.NTFSettings(max_iterations=100, tol=1e-4, relaxation=1.0)
_WITHIN_DB = 1.0
#: the paper's NTF (Eq. 4) in ``time_to_target``, from its transparent start (the baseline)
_PAPER = planner.NTFSettings.paper()
#: ``time_to_target``'s options beside the default NTF (from the default start, and
#: coarse-to-fine from the paper's too): coarse-to-fine (half-resolution iterations before the
#: full NTF; the coarse fit of both benchmark scenes has converged after 10: the same PSNR after
#: 30), momentum without the line search, and neither (the over-relaxed updates alone)
_OPTIONS = {
    "coarse": planner.NTFSettings(coarse_iterations=10),
    "no-line-search": planner.NTFSettings(line_search=False),
    "plain": planner.NTFSettings(momentum=False, line_search=False),
}


# ----------------------------------------------------------------------------------------------
# timing


def copy_bandwidth(device, *, repeats: int = 5, n_bytes: int = _BANDWIDTH_BYTES) -> float:
    """The device's copy bandwidth in bytes per ms: ``2 n_bytes`` (one read and one write stream)
    over the median time of a ``copy_`` between two float32 buffers of ``n_bytes`` each."""
    if not (isinstance(n_bytes, int) and n_bytes >= _BYTES):
        raise ValueError(f"n_bytes must be an int >= {_BYTES}, got {n_bytes!r}")
    src = torch.rand(n_bytes // _BYTES, device=device)
    dst = torch.empty_like(src)
    ms = time_ms(lambda: dst.copy_(src), device, repeats=max(repeats, 5), warmup=2)
    return 2 * src.numel() * _BYTES / ms


def floor_ms(n_bytes: int, bandwidth: float) -> float:
    """The floor of an algorithm that must touch ``n_bytes`` bytes at ``bandwidth`` bytes per ms
    (:func:`copy_bandwidth`), in ms."""
    if not (isinstance(n_bytes, int) and n_bytes > 0):
        raise ValueError(f"n_bytes must be a positive int, got {n_bytes!r}")
    if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth must be a positive number of bytes per ms, got {bandwidth!r}")
    return n_bytes / bandwidth


def pass_bytes(
    model: layers.StackModel, channels: int, forward: int = 0, adjoint_stacks: Sequence[int] = ()
) -> int:
    """Bytes the two-layer model must touch for ``forward`` forward passes and one adjoint pass
    per entry of ``adjoint_stacks`` (its number ``G`` of stacks) over every pupil view and slice
    of ``model`` (``model.n_views``): per view and slice a forward pass reads two views and writes
    the retinal image, an adjoint pass reads the fixed layer's view and ``G`` retinal images and
    writes ``G`` sums; every image is ``channels`` float32 planes of the retina's grid."""
    image = channels * model.back_hw[0] * model.back_hw[1] * _BYTES
    per_view = 3 * forward + sum(1 + 2 * g for g in adjoint_stacks)
    return sum(model.n_views) * per_view * image


def _fit_model(geometry: layers.LayerGeometry, front_hw, back_hw, focus_dpt) -> layers.StackModel:
    """The forward model NTF fits (the accurate eye at :data:`gazelayer.decompose.FIT_CELL_PX`)."""
    return layers.StackModel.create(geometry, front_hw, back_hw, focus_dpt, cell_px=decompose.FIT_CELL_PX)


def ntf_bytes(model: layers.StackModel, channels: int, iterations: int, starts: int = 1) -> int:
    """:func:`pass_bytes` of an NTF (:func:`gazelayer.decompose.ntf_steps`): one forward pass per
    candidate start, then per iteration two forward passes and two adjoint passes of two stacks
    (numerator and denominator)."""
    return pass_bytes(model, channels, starts + 2 * iterations, (2, 2) * iterations)


def render_bytes(scene: Scene, slices: int) -> int:
    """Bytes a focal stack of ``slices`` must touch: the scene read (colour and depth) and each
    slice written, per slice."""
    return slices * (scene.color.shape[0] + 1 + 3) * scene.height * scene.width * _BYTES


# ----------------------------------------------------------------------------------------------
# inputs


def bench_scene(size: int, device=None) -> Scene:
    """The deterministic benchmark scene: ``size`` x ``size`` pixels at the prototype's back pitch,
    a seeded uniform-noise colour texture on a wall slanting from 0.8 dpt (left) to 1.6 dpt
    (right) with a square of side ``size / 4`` at 2.0 dpt in the middle."""
    if not (isinstance(size, int) and size >= 8):
        raise ValueError(f"size must be an int >= 8 pixels, got {size!r}")
    g = torch.Generator().manual_seed(1234)
    color = torch.rand(3, size, size, generator=g)
    depth = torch.linspace(0.8, 1.6, size)[None, :].repeat(size, 1)
    a, b = 3 * size // 8, 3 * size // 8 + max(1, size // 4)
    depth[a:b, a:b] = 2.0
    fov = optics.prototype().window(size).back.fov_rad
    return Scene(color.to(device), depth.to(device), fov, "bench")


def bench_planes_scene(size: int, device=None) -> Scene:
    """A genuinely layered benchmark scene (where no single plane is a good answer): the left
    half at 1.3 dpt and the right half at 1.0 dpt (the layered volume's ends), textured with
    seeded noise at the front panel's resolution (upsampled x2, so that the front can show it
    sharp), at the prototype's back pitch."""
    if not (isinstance(size, int) and size >= 8):
        raise ValueError(f"size must be an int >= 8 pixels, got {size!r}")
    g = torch.Generator().manual_seed(4321)
    low = torch.rand(1, 3, size // 2, size // 2, generator=g)
    color = torch.nn.functional.interpolate(low, size=(size, size), mode="bilinear", align_corners=False)[0]
    depth = torch.full((size, size), _LAYERED[1])
    depth[:, : size // 2] = _LAYERED[0]
    fov = optics.prototype().window(size).back.fov_rad
    return Scene(color.clamp(0, 1).to(device), depth.to(device), fov, "bench-planes")


def bench_calibration() -> align.Calibration:
    """A non-trivial calibration: magnification changing with position, a small rotation, a back
    layer slightly shifted, and lateral chromatic aberration (per-channel radial distortion)."""
    dist = tuple((0.02 + 0.002 * c, -0.005, 0.0, 0.0, 0.0) for c in range(align.N_CHANNELS))
    front = align.LayerCalibration(
        1.0, ((1.0, 0.01), (1.0, 0.01)), ((0.0,), (0.0,)), 0.002, 0.0, distortion=dist
    )
    back = align.LayerCalibration(
        1.0,
        ((1.0, -0.02), (1.0, -0.02)),
        ((0.003,), (-0.002,)),
        -0.001,
        0.0,
        ((1.0, 0.0, 0.004), (0.0, 1.0, -0.003)),
        dist,
    )
    return align.Calibration(front, back)


# ----------------------------------------------------------------------------------------------
# baseline: Eq. 2 as explicit sparse matrices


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


# ----------------------------------------------------------------------------------------------
# baseline: focal stack as a per-layer loop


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


# ----------------------------------------------------------------------------------------------
# time to a new target (issue 19)


@dataclass(frozen=True)
class TargetRun:
    """One timed run of a new target through :func:`gazelayer.planner.steps`.

    Attributes:
        step_ms: per published step, the wall time from the target (before planning) to it (ms;
            median over the repeats).
        psnr_db: per step, the PSNR of its patterns under the judging eye against the plan's
            focal stack, slice-weighted (dB).
        converged_db: the converged pattern's PSNR (dB).
        ntf_iterations: per step, the NTF iterations made.
        floor_bytes: per step, the bytes the work up to it must touch (:func:`pass_bytes`).
    """

    step_ms: tuple[float, ...]
    psnr_db: tuple[float, ...]
    converged_db: float
    ntf_iterations: tuple[int, ...]
    floor_bytes: tuple[int, ...]

    def within(self, db: float = _WITHIN_DB) -> int | None:
        """The first step within ``db`` dB of the converged PSNR, ``None`` if none is."""
        return next((k for k, p in enumerate(self.psnr_db) if p >= self.converged_db - db), None)


def _psnr_db(model: layers.StackModel | None, stack, weights, front, back) -> float:
    perceived = model.perceive(front, back).clamp(0, 1) if model is not None else back[None].clamp(0, 1)
    mse = float(decompose.weighted_objective(stack, perceived, weights))
    return math.inf if mse == 0 else -10 * math.log10(mse)


@dataclass(frozen=True, eq=False)
class Reference:
    """What the steps of a target are judged against (:func:`time_to_target`), the same for every
    start and option of one target on one scene.

    Attributes:
        stack: the plan's focal stack ``(N, C, H, W)`` (the varifocal mode: its image, ``N = 1``).
        weights: its slice weights ``(N,)``.
        judge: the judging eye's model (the accurate eye's default cells); ``None`` in the
            varifocal mode, whose only step is its target.
        converged_db: the best PSNR of the converged patterns (:func:`converged_patterns`), dB.
    """

    stack: torch.Tensor
    weights: torch.Tensor
    judge: layers.StackModel | None
    converged_db: float

    @staticmethod
    def of(scene: Scene, plan: planner.Plan, device=None) -> Reference:
        """The reference of ``plan``'s target on ``scene`` (the converged patterns computed)."""
        device = scene.color.device if device is None else torch.device(device)
        eye = plan.display.eye
        if plan.mode is Mode.VARIFOCAL:
            image = render.dof_image(scene, plan.focus_dpt, eye)[None]
            return Reference(image, torch.ones(1, dtype=torch.float64), None, math.inf)
        stack = render.focal_stack(scene, plan.stack_dpt, eye)
        hw = (scene.height, scene.width)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
        judge = layers.StackModel.create(
            geometry, plan.display.front_hw(hw), hw, plan.stack_dpt, device=device
        )
        best = max(_psnr_db(judge, stack, plan.weights, *ref) for ref in converged_patterns(scene, plan))
        return Reference(stack, plan.weights, judge, best)


def time_to_target(
    scene: Scene,
    plan: planner.Plan,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    *,
    repeats: int = 3,
    device=None,
    reference: Reference | None = None,
) -> TargetRun:
    """Time ``plan`` (a new target, see the module docstring) on ``scene`` through
    :func:`gazelayer.planner.steps` from ``init`` (the previous patterns, or ``None``): one
    warm-up run, then ``repeats`` timed runs (the plan is made again inside each, from its
    target); every step's patterns are judged after the timing, against ``reference``
    (:meth:`Reference.of` the plan when ``None``)."""
    device = scene.color.device if device is None else torch.device(device)
    maker = planner.Planner(plan.display, plan.config)

    def one():
        sync(device)
        t0 = time.perf_counter()
        out = []
        for s in planner.steps(maker.plan(plan.target), scene, init):
            sync(device)
            out.append(((time.perf_counter() - t0) * 1e3, s))
        return out

    one()
    runs = [one() for _ in range(repeats)]
    if len({len(r) for r in runs}) != 1:
        raise RuntimeError("the steps of one plan differ between runs")
    step_ms = tuple(statistics.median(r[k][0] for r in runs) for k in range(len(runs[0])))
    steps = [s for _, s in runs[0]]
    ref = Reference.of(scene, plan, device) if reference is None else reference
    psnr = tuple(_psnr_db(ref.judge, ref.stack, ref.weights, s.front, s.back) for s in steps)
    return TargetRun(
        step_ms,
        psnr,
        ref.converged_db,
        tuple(s.ntf_iterations for s in steps),
        _step_bytes(scene, plan, steps, init),
    )


def converged_patterns(scene: Scene, plan: planner.Plan) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Candidates for the converged patterns of ``plan``'s target, each run to a relative change
    of 1e-4 (at most 100 iterations): the paper's decomposition (transparent start, or the closed
    form in the panel-aligned mode, Eq. 4 as printed in its ratio-of-sums form) and the same
    from the closed form with over-relaxed updates (:attr:`gazelayer.planner.NTFSettings.relaxation`
    2), which reaches a better optimum where Eq. 4's steps crawl (the two-plane scene), and that
    with momentum (:attr:`gazelayer.planner.NTFSettings.momentum`), better still there, and that
    with the line search (:attr:`gazelayer.planner.NTFSettings.line_search`), and the last from
    the depth split (:func:`gazelayer.decompose.depth_split`), the best there.
    :meth:`Reference.of` takes the one the judging eye rates best."""
    out = []
    for start, relaxation, momentum, line_search in (
        (planner.LayeredStart.TRANSPARENT, 1.0, False, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, False, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, True, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, True, True),
        (planner.LayeredStart.DEPTH_SPLIT, 2.0, True, True),
    ):
        ntf = dataclasses.replace(
            _CONVERGED, relaxation=relaxation, momentum=momentum, line_search=line_search
        )
        config = dataclasses.replace(
            plan.config,
            ntf=ntf,
            panel_aligned_refine=_CONVERGED.max_iterations,
            layered_start=start,
            warm_start=False,
        )
        ref = planner.run(planner.Planner(plan.display, config).plan(plan.target), scene)
        out.append((ref.front, ref.back))
    return out


def _step_bytes(scene: Scene, plan: planner.Plan, steps, init) -> tuple[int, ...]:
    """Per step, the bytes the work up to it must touch: the slices rendered so far (all of them
    before an NTF iteration), the closed form's and the depth split's inputs and outputs where
    they ran, and the NTF's passes (:func:`ntf_bytes`, one start pass per candidate), the
    half-resolution fit's first where there is one (``coarse_iterations``)."""
    if plan.mode is Mode.VARIFOCAL:
        return (render_bytes(scene, 1),)
    Start = planner.LayeredStart
    c, n = scene.color.shape[0], len(plan.stack_dpt)
    kind = plan.config.layered_start if plan.mode is Mode.LAYERED else None
    hybrid = kind is not None and kind.hybrid
    pair = _nbytes(steps[0].front, steps[0].back)
    closed = 2 * pair if kind in (None, Start.CLOSED_FORM) or hybrid else 0  # 2 slices in, 2 out
    split = 0
    if kind in (Start.DEPTH_SPLIT, Start.VARIFOCAL_THEN_BEST):  # colour and depth in, a pair out
        split = _nbytes(scene.color, scene.depth_dpt) + pair
    shown_first = kind is not Start.TRANSPARENT
    first_slices = {None: 2, Start.CLOSED_FORM: 2, Start.DEPTH_SPLIT: 0}.get(kind, 1)
    geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, plan.display.eye)
    model = _fit_model(geometry, steps[0].front.shape[-2:], steps[0].back.shape[-2:], plan.stack_dpt)
    warm = plan.config.warm_start and init is not None and kind is not None
    starts = 1 + (warm and kind is not Start.TRANSPARENT)
    coarse_model, coarse_starts = None, starts
    if kind is not None and plan.config.ntf.coarse_iterations:  # the half-resolution fit first
        half = [decompose.half_hw(x.shape[-2:]) for x in (steps[0].front, steps[0].back)]
        coarse_model = _fit_model(geometry, *half, plan.stack_dpt)
        starts += 1  # its upsampled patterns are one more candidate
    starts += hybrid + (kind is Start.VARIFOCAL_THEN_BEST)  # the shown image's objective, the split
    out = []
    for k, s in enumerate(steps):
        if k == 0 and shown_first:
            out.append(render_bytes(scene, first_slices) + (0 if hybrid else closed + split))
        else:
            coarse = (
                0 if coarse_model is None else ntf_bytes(coarse_model, c, s.coarse_iterations, coarse_starts)
            )
            out.append(
                render_bytes(scene, n)
                + closed
                + split
                + coarse
                + ntf_bytes(model, c, s.ntf_iterations, starts)
            )
    return tuple(out)


# ----------------------------------------------------------------------------------------------
# the cases


@dataclass(frozen=True)
class CaseResult:
    """One benchmark case. Times in ms (medians); ``baseline_ms`` is ``None`` where there is no
    baseline (or it was skipped, see ``note``); ``max_abs_diff`` compares the outputs of the two;
    ``detail`` holds a case's own figures (e.g. the PSNRs of ``time_to_target``)."""

    name: str
    size: int
    ms: float | None
    baseline_ms: float | None
    floor_ms: float | None
    baseline: str = ""
    note: str = ""
    max_abs_diff: float | None = None
    detail: dict = dataclasses.field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        """How many times faster than the baseline."""
        return None if self.baseline_ms is None or self.ms is None else self.baseline_ms / self.ms

    @property
    def x_floor(self) -> float | None:
        """``ms`` in units of the floor."""
        return None if self.ms is None or self.floor_ms is None else self.ms / self.floor_ms

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "size": self.size,
            "ms": self.ms,
            "baseline_ms": self.baseline_ms,
            "floor_ms": self.floor_ms,
            "x_floor": self.x_floor,
            "detail": self.detail,
        }


@dataclass(frozen=True)
class BenchReport:
    """All cases of one run and where they ran; ``bandwidth`` is the copy bandwidth (bytes per
    ms) the floors were computed with."""

    device: str
    threads: int
    dtype: str
    size: int
    front_px: int
    cases: tuple[CaseResult, ...]
    bandwidth: float = math.nan

    def to_json(self) -> dict:
        """The machine-readable form: ``{"device", "threads", "copy_gb_per_s", "cases": [{"name",
        "size", "ms", "baseline_ms", "floor_ms", "x_floor", "detail"}, ...]}``."""
        return {
            "device": self.device,
            "threads": self.threads,
            "copy_gb_per_s": self.bandwidth / 1e6,
            "cases": [c.to_json() for c in self.cases],
        }

    def table(self) -> str:
        """A plain-text table of the cases."""
        head = (
            f"device {self.device}, threads {self.threads}, dtype {self.dtype}, back {self.size}x{self.size} px, "
            f"front {self.front_px}x{self.front_px} px, torch {torch.__version__}, "
            f"copy bandwidth {self.bandwidth / 1e6:.1f} GB/s"
        )
        rows = [
            ("case", "size", "ms", "baseline", "baseline ms", "ratio", "floor ms", "x floor", "max |diff|")
        ]

        def num(v, fmt):
            return "-" if v is None else format(v, fmt)

        for c in self.cases:
            rows.append(
                (
                    c.name,
                    f"{c.size}^2",
                    num(c.ms, ".2f"),
                    c.baseline or "-",
                    num(c.baseline_ms, ".2f"),
                    "-" if c.ratio is None else f"{c.ratio:.1f}x",
                    num(c.floor_ms, ".3f"),
                    num(c.x_floor, ".0f"),
                    num(c.max_abs_diff, ".1e"),
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = [head] + [
            "  ".join(v.ljust(wd) if i in (0, 3) else v.rjust(wd) for i, (v, wd) in enumerate(zip(r, widths)))
            for r in rows
        ]
        notes = [f"  {c.name}: {c.note}" for c in self.cases if c.note]
        return "\n".join(lines + (["notes:"] + notes if notes else []))


def _nbytes(*tensors_or_counts) -> int:
    return sum(int(t.numel()) * _BYTES if isinstance(t, torch.Tensor) else int(t) for t in tensors_or_counts)


def _diff(a, b) -> float:
    a = torch.as_tensor(a).detach().double().cpu()
    b = torch.as_tensor(b).detach().double().cpu()
    return float((a - b).abs().max())


class _Bench:
    def __init__(self, size: int, device: torch.device, repeats: int):
        self.size, self.device, self.repeats = size, device, repeats
        self.display = optics.prototype().window(size)
        self.scene = bench_scene(size, device)
        self.fov = self.scene.fov_rad
        self.eye = self.display.eye
        self.front_hw = self.display.front_hw((size, size))
        self.stack_dpt = render.stack_depths(*_LAYERED, _STACK_SPACING_DPT)
        self._stack = None
        self.bandwidth = copy_bandwidth(device, repeats=repeats)

    def geometry(self, front_dpt: float, back_dpt: float) -> layers.LayerGeometry:
        return layers.LayerGeometry(front_dpt, back_dpt, self.fov, self.eye)

    def time(self, fn) -> float:
        return time_ms(fn, self.device, repeats=self.repeats)

    def floor(self, n_bytes: int) -> float:
        return floor_ms(int(n_bytes), self.bandwidth)

    @property
    def stack(self) -> torch.Tensor:
        if self._stack is None:
            self._stack = render.focal_stack(self.scene, self.stack_dpt, self.display.eye)
        return self._stack

    def patterns(self) -> tuple[torch.Tensor, torch.Tensor]:
        g = torch.Generator().manual_seed(7)
        front = 0.2 + 0.8 * torch.rand(3, *self.front_hw, generator=g)
        back = 0.2 + 0.8 * torch.rand(3, self.size, self.size, generator=g)
        return front.to(self.device), back.to(self.device)

    def fit_model(self, front_dpt: float, back_dpt: float, focus_dpt) -> layers.StackModel:
        return _fit_model(self.geometry(front_dpt, back_dpt), self.front_hw, (self.size,) * 2, focus_dpt)

    # -- cases ---------------------------------------------------------------------------------

    def focal_stack(self) -> CaseResult:
        depths = self.stack_dpt.tolist()
        ours = render.focal_stack(self.scene, depths, self.display.eye)
        ms = self.time(lambda: render.focal_stack(self.scene, depths, self.display.eye))
        base = loop_focal_stack(self.scene, depths, self.display.eye)
        base_ms = self.time(lambda: loop_focal_stack(self.scene, depths, self.display.eye))
        floor = self.floor(render_bytes(self.scene, len(depths)))
        return CaseResult(
            "focal_stack",
            self.size,
            ms,
            base_ms,
            floor,
            "per-layer loop",
            f"{len(depths)} slices {depths[0]:.1f}-{depths[-1]:.1f} dpt",
            _diff(ours, base),
        )

    def _sparse_note(self) -> str:
        return f"sparse baseline skipped above {SPARSE_MAX_PX}^2 (its matrices outgrow memory)"

    def _eq1_note(self, accurate_ms: float, eq1_ms: float) -> str:
        return (
            f"Eq. 1 grid (fast, biased): {eq1_ms:.2f} ms, the accurate eye costs {accurate_ms / eq1_ms:.1f}x"
        )

    def perceive(self) -> CaseResult:
        front, back = self.patterns()
        near, far = _LAYERED
        focus = (near + far) / 2  # between the layers: both are shifted in every view
        geometry = self.geometry(near, far)
        args = (geometry, focus)
        eq1 = layers.PupilSampling.EQ1
        ms = self.time(lambda: layers.perceive(front, back, *args))
        ours_eq1 = layers.perceive(front, back, *args, sampling=eq1)
        eq1_ms = self.time(lambda: layers.perceive(front, back, *args, sampling=eq1))
        judge = layers.StackModel.create(geometry, self.front_hw, (self.size,) * 2, [focus])
        cells = judge.n_views[0]
        note = (
            f"focus {focus:.2f} dpt between the layers, {cells} views (cells + residuals); "
            + self._eq1_note(ms, eq1_ms)
        )
        floor = self.floor(pass_bytes(judge, front.shape[0], forward=1))
        if self.size > SPARSE_MAX_PX:
            return CaseResult("perceive", self.size, ms, None, floor, "", f"{note}; {self._sparse_note()}")
        model = SparseTwoLayer.create(self.front_hw, (self.size,) * 2, geometry, [focus])
        f_np, b_np = front.cpu().numpy(), back.cpu().numpy()
        base = model.perceive(f_np, b_np)[0]
        base_ms = self.time(lambda: model.perceive(f_np, b_np))
        views = len(model.front_mats[0])
        return CaseResult(
            "perceive",
            self.size,
            ms,
            base_ms,
            floor,
            "scipy.sparse Eq. 2",
            f"{note} ({views} views; sparse matrices: {model.nnz / 1e6:.1f} M weights; |diff| against Eq. 1)",
            _diff(ours_eq1, base),
        )

    def ntf_iteration(self) -> CaseResult:
        """An NTF iteration after the first (Eq. 4, ``relaxation=1``), on a built model: the time
        between two steps of :func:`gazelayer.decompose.ntf_steps` (median over ``repeats``
        iterations after a warm-up one), against the sparse model's iteration from a known
        perceived stack (:func:`sparse_ntf_update`, its matrices built beforehand, as our model
        is); the notes add ``ntf(max_iterations=1)`` whole (checks, model, start, one iteration)."""
        stack = self.stack
        n = stack.shape[0]
        weights = torch.full((n,), 1.0 / n, dtype=torch.float64)
        near, far = _LAYERED
        geometry = self.geometry(near, far)

        def call(sampling=layers.PupilSampling.ACCURATE):
            return decompose.ntf(
                stack,
                self.stack_dpt,
                weights,
                geometry,
                self.front_hw,
                decompose.NTFSettings(
                    1, 0.0, relaxation=1.0, momentum=False, line_search=False, sampling=sampling
                ),
            )

        steps = decompose.ntf_steps(
            stack,
            self.stack_dpt,
            weights,
            geometry,
            self.front_hw,
            decompose.NTFSettings.paper(self.repeats + 2, 0.0),
        )
        next(steps)  # the start; time_ms's warm-up is the first iteration (filters built at first use)
        ms = self.time(lambda: next(steps))
        steps.close()
        call_ms = self.time(call)
        res = call(layers.PupilSampling.EQ1)
        eq1_ms = self.time(lambda: call(layers.PupilSampling.EQ1))
        c = stack.shape[1]
        fit = self.fit_model(near, far, self.stack_dpt)
        floor = self.floor(ntf_bytes(fit, c, 1, starts=0))
        note = (
            f"an iteration after the first, median of {self.repeats} (iterations 2-{self.repeats + 1}); "
            f"ntf(max_iterations=1) whole (checks, model, start, one iteration) {call_ms:.3g} ms "
            f"({self._eq1_note(call_ms, eq1_ms)}); floor: {sum(fit.n_views)} views (cells + residuals) "
            f"over {n} slices, 2 forward passes, 2 adjoint passes of 2 stacks"
        )
        if self.size > SPARSE_MAX_PX:
            return CaseResult(
                "ntf_iteration", self.size, ms, None, floor, "", f"{note}; {self._sparse_note()}"
            )
        model = SparseTwoLayer.create(self.front_hw, (self.size,) * 2, geometry, self.stack_dpt.tolist())
        target, w_np = stack.cpu().numpy(), weights.numpy()
        ones_f = np.ones((c, *self.front_hw), np.float32)
        ones_b = np.ones((c, self.size, self.size), np.float32)
        bf, bb, _ = sparse_ntf_iteration(model, target, w_np, ones_f, ones_b)
        perceived = model.perceive(bf, bb)
        base_ms = self.time(lambda: sparse_ntf_update(model, target, w_np, bf, bb, perceived))
        base_call_ms = self.time(lambda: sparse_ntf_iteration(model, target, w_np, ones_f, ones_b))
        diff = max(_diff(res.front, bf), _diff(res.back, bb))
        return CaseResult(
            "ntf_iteration",
            self.size,
            ms,
            base_ms,
            floor,
            "scipy.sparse Eq. 2",
            f"{note}; the sparse iteration with its start perceive {base_call_ms:.3g} ms, "
            f"{base_call_ms / call_ms:.3g}x our whole call (sparse: "
            f"{sum(len(v) for v in model.front_mats)} views in all; |diff| of one iteration against Eq. 1)",
            diff,
        )

    def panel_aligned(self) -> CaseResult:
        near, far = _PANEL_ALIGNED
        stack = render.focal_stack(self.scene, [far, near], self.display.eye)
        # one system per geometry, its spectra kept on it (what a caller reusing a geometry does)
        system = panel_aligned.panel_aligned_system(
            tuple(stack[0].shape), self.geometry(near, far), self.front_hw
        )
        args = (system, stack[1], stack[0])
        ours = panel_aligned.system_closed_form(*args, order=10)
        ms = self.time(lambda: panel_aligned.system_closed_form(*args, order=10))
        base = panel_aligned.system_iterate(*args, steps=10)
        base_ms = self.time(lambda: panel_aligned.system_iterate(*args, steps=10))
        floor = self.floor(_nbytes(stack, *ours))
        diff = max(_diff(ours[0], base[0]), _diff(ours[1], base[1]))
        return CaseResult(
            "panel_aligned",
            self.size,
            ms,
            base_ms,
            floor,
            "m=10 steps of Eq. 5",
            "closed form (Eq. 6, order 10) vs 10 Jacobi steps, symmetric edges",
            diff,
        )

    def align(self) -> CaseResult:
        front, back = self.patterns()
        calib = bench_calibration()
        near, far = _LAYERED
        out = align.align_patterns(front, back, near, far, calib)
        ms = self.time(lambda: align.align_patterns(front, back, near, far, calib))
        floor = self.floor(_nbytes(front, back, *out))
        return CaseResult(
            "align", self.size, ms, None, floor, note="non-identity calibration with per-channel distortion"
        )

    def _frame(self, name: str, target: displays.Target) -> CaseResult:
        ours = displays.Ours(self.display)
        calib = bench_calibration()

        def fn():
            shown = ours.show(self.scene, target)
            return shown, align.align_patterns(
                shown.front, shown.back, shown.front_dpt, shown.back_dpt, calib
            )

        shown, panels = fn()
        ms = self.time(fn)
        n_bytes = _nbytes(shown.front, shown.back, *panels)  # the alignment
        plan = planner.Planner(self.display).plan(target)
        if plan.mode is Mode.VARIFOCAL:
            n_bytes += render_bytes(self.scene, 1)
        else:
            fit = self.fit_model(plan.front_dpt, plan.back_dpt, plan.stack_dpt)
            n_bytes += render_bytes(self.scene, len(plan.stack_dpt))
            n_bytes += ntf_bytes(fit, shown.back.shape[0], shown.iterations)
        return CaseResult(
            name,
            self.size,
            ms,
            None,
            self.floor(n_bytes),
            note=f"Ours.show ({shown.mode.name.lower()}, {shown.iterations} NTF iterations) + align",
        )

    def frame_varifocal(self) -> CaseResult:
        f = _VARIFOCAL_DPT
        return self._frame("frame_varifocal", displays.Target(f, ViewVolume(f + 0.05, f - 0.05)))

    def frame_panel_aligned(self) -> CaseResult:
        near, far = _PANEL_ALIGNED
        return self._frame("frame_panel_aligned", displays.Target((near + far) / 2, ViewVolume(near, far)))

    def frame_layered(self) -> CaseResult:
        near, far = _LAYERED
        return self._frame("frame_layered", displays.Target((near + far) / 2, ViewVolume(near, far)))

    def time_to_target(self) -> list[CaseResult]:
        """(a) the first pattern and (b) a pattern within 1 dB of the converged one after a new
        target, per mode; layered per start, cold and warm (see the module docstring)."""
        calib = bench_calibration()
        front, back = self.patterns()
        align_ms = self.time(lambda: align.align_patterns(front, back, *_LAYERED, calib))
        align_bytes = _nbytes(front, back, front, back)
        f = _VARIFOCAL_DPT
        near, far = _LAYERED
        variants = [
            ("varifocal", displays.Target(f, ViewVolume(f + 0.05, f - 0.05)), planner.PlannerConfig(), None),
            (
                "panel_aligned",
                displays.Target(sum(_PANEL_ALIGNED) / 2, ViewVolume(*_PANEL_ALIGNED)),
                planner.PlannerConfig(),
                None,
            ),
        ]
        layered = displays.Target((near + far) / 2, ViewVolume(near, far))
        previous = {}
        for label, move in _MOVES_DPT.items():
            prev = planner.Planner(self.display).plan(
                displays.Target((near + far) / 2 + move, ViewVolume(near + move, far + move))
            )
            last = planner.run(prev, self.scene)
            previous[label] = (last.front, last.back)
        default = planner.PlannerConfig().layered_start
        planes = bench_planes_scene(self.size, self.device)
        paper = planner.LayeredStart.TRANSPARENT

        def cold(start, ntf=None):  # the paper's start with the paper's NTF
            ntf = ntf or (_PAPER if start is paper else planner.NTFSettings())
            return planner.PlannerConfig(layered_start=start, ntf=ntf)

        for start in planner.LayeredStart:
            variants.append((f"layered-{start.value}", layered, cold(start), None))
            if start in (paper, default):
                warm = dataclasses.replace(cold(start), warm_start=True)
                for label, init in previous.items():
                    variants.append((f"layered-{start.value}-warm-{label}", layered, warm, init))
        options = [  # coarse-to-fine from the paper's start too, the others from the default's
            (
                f"layered-{paper.value}-coarse",
                layered,
                cold(paper, dataclasses.replace(_PAPER, coarse_iterations=10)),
                None,
            )
        ] + [
            (f"layered-{default.value}-{name}", layered, cold(default, ntf), None)
            for name, ntf in _OPTIONS.items()
        ]
        variants += options
        for start in planner.LayeredStart:  # the scene where a plane is no answer
            variants.append((f"planes/layered-{start.value}", layered, cold(start), None))
        variants += [(f"planes/{label}", *rest) for label, *rest in options]
        out, baseline, references = [], {}, {}
        for label, target, config, init in variants:
            scene = planes if label.startswith("planes/") else self.scene
            plan = planner.Planner(self.display, config).plan(target)
            key = (scene.name, plan.mode)  # every start of one target shares its reference
            if key not in references:
                references[key] = Reference.of(scene, plan, self.device)
            run = time_to_target(
                scene, plan, init, repeats=self.repeats, device=self.device, reference=references[key]
            )
            k = run.within()
            ntf = {Mode.LAYERED: plan.config.ntf, Mode.PANEL_ALIGNED: plan.config.refine_settings}.get(
                plan.mode
            )
            detail = {
                "variant": label,
                "mode": plan.mode.value,
                "psnr_db": list(run.psnr_db),
                "converged_db": run.converged_db,
                "step_ms": list(run.step_ms),
                "ntf_iterations": list(run.ntf_iterations),
                "coarse_iterations": 0 if ntf is None else ntf.coarse_iterations,
                "momentum": ntf is not None and ntf.momentum,
                "line_search": ntf is not None and ntf.line_search,
                "align_ms": align_ms,
                "psnr_at_1s_db": next(
                    (p for t, p in zip(run.step_ms[::-1], run.psnr_db[::-1]) if t + align_ms <= 1000.0), None
                ),
            }
            for what, idx in (("first", 0), ("1dB", k)):
                ms = None if idx is None else run.step_ms[idx] + align_ms
                floor = None if idx is None else self.floor(run.floor_bytes[idx] + align_bytes)
                group = label.split("layered-")[0]  # the scene
                if label.endswith("layered-transparent"):
                    baseline[group, what] = ms
                base = baseline.get((group, what)) if "layered-" in label else None
                psnr = "never" if idx is None else f"{run.psnr_db[idx]:.1f} dB"
                if plan.mode is Mode.VARIFOCAL:
                    psnr = "exact (the target is this image)"
                out.append(
                    CaseResult(
                        f"to_target_{what}:{label}",
                        self.size,
                        ms,
                        base,
                        floor,
                        "paper's start" if base is not None else "",
                        f"{psnr} (converged {run.converged_db:.1f} dB), step "
                        f"{'-' if idx is None else idx + 1} of {len(run.psnr_db)}, "
                        f"{'-' if idx is None else run.ntf_iterations[idx]} NTF iterations, + align",
                        detail={**detail, "step": idx},
                    )
                )
        return out


def run_bench(
    device="cpu",
    size: int = 256,
    repeats: int = 5,
    cases: Sequence[str] | None = None,
    progress: bool = False,
) -> BenchReport:
    """Run the benchmark ``cases`` (default all of :data:`CASES`) at ``size`` x ``size`` back pixels
    (>= 8; the reported sizes are 256, 720 and 1440) on ``device``, ``repeats`` timed runs each
    (after one warm-up). ``progress`` shows a tqdm bar (stderr) over the cases."""
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda requested but torch.cuda.is_available() is False")
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats must be an int >= 1, got {repeats!r}")
    names = tuple(CASES if cases is None else cases)
    unknown = [c for c in names if c not in CASES]
    if unknown or not names:
        raise ValueError(f"cases must be a non-empty subset of {CASES}, got {list(names)}")
    from tqdm.auto import tqdm

    bench = _Bench(size, device, repeats)
    results = []
    for name in tqdm(names, desc=f"bench {size}^2", unit="case", disable=not progress, leave=False):
        with torch.no_grad():
            got = getattr(bench, name)()
        results.extend(got if isinstance(got, list) else [got])
    return BenchReport(
        str(device),
        torch.get_num_threads(),
        "float32",
        size,
        bench.front_hw[1],
        tuple(results),
        bench.bandwidth,
    )
