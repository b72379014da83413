"""The two-layer multiplicative forward model (paper Sec. 3.4, Eq. 1-2; docs/design.md "The optics" 1-2).

An eye focused at ``D_f`` dpt looks through a front pattern ``p1`` whose virtual image lies at
``D1`` and a back pattern ``p2`` at ``D2``. The ray through pupil point ``u`` (m) that reaches
retinal angle ``x`` (rad) crosses layer ``i`` at ``x + u (D_i - D_f)``, so the retinal image is

    r(x) = mean_u  p1(x + u (D1 - D_f)) * p2(x + u (D2 - D_f))            (Eq. 2)

the mean over the pupil disc. Both layers cover the same field: ``fov_rad`` across the width and
``fov_rad * H / W`` down the height of the back grid; the retina is sampled on the back grid, and
the front reaches it by bilinear resampling with clamped edges (``align_corners=False``).

Two ways to take the mean over the pupil (:class:`PupilSampling`):

* ``ACCURATE`` (the default; issue 13): the eye that judges every result. The pupil disc is split
  into cells (:func:`gazelayer.optics.pupil_cells`, :func:`cell_side` per side); through each cell
  each layer is seen shifted and box-blurred by the cell, both as exact transfer functions in the
  Fourier domain of the replicate-padded layer, and the two residuals that make each layer's cells
  add up to the true disc (:func:`gazelayer.optics.disc_transfer`) enter as two more views (see
  "the accurate model" in :mod:`.accurate`). Through one constant (e.g. transparent) layer it is
  *exactly* the true disc blur of the other, :func:`gazelayer.render.disc_blur` (the front blurred on the
  retina's grid after its resampling: what the eye sees of the front panel), at every circle of
  confusion down to zero; with the eye focused on a layer it is exactly ``p_i * disc_blur(p_j)``.
  With both layers patterned and blurred it is second-order accurate in the cells' size. Far
  from both layers a slice is computed in the frame that moves with one layer (:mod:`.relative`),
  where the cells need only resolve the difference of the two layers' circles of confusion.
* ``EQ1``: the paper's Eq. 1, the pupil sampled on the grid :func:`gazelayer.optics.pupil_offsets_m`
  of :func:`gazelayer.optics.pupil_side` points per side from the largest circle of confusion,
  each view a bilinear shift. Fast, but biased exactly where the paper's decisions live: below
  half a pixel of circle of confusion one view and no blur at all, above it the bilinear tent on
  top of the disc (0.72 instead of 0.91 contrast at 0.31 cycles/px for a 0.9 px disc).

Measured (``python`` on 64 px windows at the prototype's pitch, float64, PSNR of each model against
48 cells per side; uniform-noise patterns, the worst case, / smooth patterns): layers 1.3/1.0 dpt
focused at 1.15 (circles of confusion 1.1 back px, 0.54 front px): EQ1 28.7 / 55.0 dB, cells
n = 1, 2, 4, 8: 47.6 / 75.4, 57.9 / 86.5, 66.0 / 95.3, 73.9 / 108.8 dB; 1.5/0.9 at 1.2 (2.2, 1.1
px): EQ1 32.9 / 55.1, cells n = 4 (the default) 56.1 / 84.0; 5.0/0.8 at 2.0 (8.6, 10.8 px): EQ1
with 23^2 views 49.4 / 63.2, 8 cells per side (the default) 50.3 / 77.8. On patterns fitted by NTF
the default is 74-88 dB from 32 cells. The options weighed: a plain set of band-limited (Fourier)
shifts on a supersampled pupil sums to a staircase disc, so it cannot be exactly the true disc
through a single layer unless the renderer used that same staircase; cells whose own blur is
part of each view converge faster and, with the two residual views, are exact for one layer at
any cell count. The cost is, per layer, one inverse FFT per cell plus one for the disc (the two
residual views are folded into the cells', see "the accurate model" in :mod:`.accurate`; the
cells' filters are separable, so the cells of a row of the grid share the column half of their
inverse transforms; the accurate eye needs fewer views than Eq. 1: see ``gazelayer bench``). Fitting (NTF) uses the
same model with cells of 1 px (:data:`gazelayer.decompose.FIT_CELL_PX`): patterns fitted with
Eq. 1 lose 0.2-2.2 dB (1.0 on average) under the accurate eye.

For one layer held fixed, the map from the other pattern to the retinal image is linear
(:class:`LayerOperator`, with its exact adjoint: conjugate transfer functions and the folded
padding, or the scatter of ``grid_sample``'s backward pass for EQ1), which is what the NTF updates
of Eq. 4 need (:mod:`gazelayer.decompose`). :meth:`StackModel.layer_views` keeps one layer's views
for the perceive and adjoint that follow (one set of FFTs per pattern and NTF half-step).

The package: :mod:`.geometry` (:class:`LayerGeometry`, :class:`PupilSampling`, the
:class:`PupilSampler` protocol both eyes implement, :class:`LayerViews`), :mod:`.eq1` (Eq. 1's
eye), :mod:`.accurate` (the accurate eye), :mod:`.relative` (its frame that moves with one layer),
:mod:`.fourier` (its Fourier grid), :mod:`.shifts` (translations shared by both),
:mod:`.model` (:class:`StackModel`, :func:`perceive`, the operators' factories),
:mod:`.operators` (:class:`LayerOperator`) and :mod:`.autograd` (the differentiable model: the
backward pass of :func:`perceive` and :meth:`StackModel.perceive` is the exact adjoint).
"""

from gazelayer import cost
from gazelayer.cost import (
    CELL_COC_CAP_PX,
    CELL_PX,
    CPU_CHUNK_ELEMENTS,
    CPU_FFT_CHUNK_ELEMENTS,
    DEVICE_CHUNK_ELEMENTS,
    cell_side,
)
from gazelayer.layers.geometry import (
    Layer,
    LayerGeometry,
    LayerViews,
    PupilSampler,
    PupilSampling,
    chunk_elements,
    fft_chunk_elements,
    max_coc_px,
    view_side,
)
from gazelayer.layers.model import StackModel, back_operator, front_operator, perceive, perceive_stack
from gazelayer.layers.operators import LayerOperator

__all__ = [
    "Layer",
    "LayerGeometry",
    "max_coc_px",
    "view_side",
    "perceive",
    "perceive_stack",
    "StackModel",
    "PupilSampling",
    "PupilSampler",
    "LayerViews",
    "cell_side",
    "CELL_PX",
    "CELL_COC_CAP_PX",
    "LayerOperator",
    "front_operator",
    "back_operator",
    "chunk_elements",
    "fft_chunk_elements",
    "CPU_CHUNK_ELEMENTS",
    "CPU_FFT_CHUNK_ELEMENTS",
    "DEVICE_CHUNK_ELEMENTS",
    "cost",
]
