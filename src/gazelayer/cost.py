"""The cost of a computation, known before it is made, and the limits on it.

Blur sizes, pupil views and depth layers follow from diopter differences (DESIGN, "The optics":
a point at ``D`` seen by an eye focused at ``D_f`` blurs into a disc of ``pupil |D - D_f| /
pitch`` pixels). Nothing in the numerics bounds those differences, so a depth map read in the
wrong unit (2000 dpt), a focus of 1e9 dpt or two layers far apart would allocate until the
machine gives up. This module computes, from the inputs alone (sizes, diopter ranges, pupil,
slices), what a call will allocate:

* :func:`focal_stack_cost` -- :func:`gazelayer.render.focal_stack` / ``dof_image``;
* the objects that allocate report their own: :meth:`gazelayer.layers.StackModel.cost` (the
  forward model, from its eye's footprint and its own layout), and
  :func:`gazelayer.decompose.fit_cost` composes the NTF's from its models';
* :func:`focus_cost` -- the gaze cone of :func:`gazelayer.focus.estimate_focus`;
  :func:`stack_depths_cost` -- :func:`gazelayer.render.stack_depths`' focus distances;
  :func:`plus_patterns` -- a decomposition's front pattern beyond the back grid (``front_px``);
  :func:`check_pupil_side` -- a pupil grid too fine to lay out;

each a :class:`Cost` (peak bytes, and the counts that drive them: depth layers, pupil views,
blur and FFT sizes); :class:`Cost` composes them (``+`` for what is held at once,
:meth:`Cost.peak` for what comes one after another). The sizes come from the functions the renderer and the forward model use
to size their own work (:mod:`gazelayer.optics`' margins and FFT lengths, the depth bins and view
counts below), so the estimate cannot drift from the work; ``tests/test_cost.py`` holds each
estimate against the memory the call really takes.

:func:`check` refuses a cost above a limit with :class:`gazelayer.errors.CostError` (an
``InputError``, so a ``ValueError``, naming what is too large and how to lower or raise it). The limit is the caller's ``max_bytes``, else
:func:`default_max_bytes`: ``$GAZELAYER_MAX_MEMORY`` (what ``gazelayer --max-memory`` sets, so
that it reaches the worker processes of a sweep too) or :data:`DEFAULT_MAX_BYTES`, sized for the
24 GB machine this project runs on, shared by several users.

The time a call takes is :mod:`gazelayer.time_cost`'s, from the same counts.

Caps that follow the physics, for the boundaries (the command line, the web viewer): the eye
accommodates over :data:`ACCOMMODATION_DPT`, its pupil spans :data:`PUPIL_M`, nothing nearer
than :data:`MAX_SCENE_DPT` can be seen at all, and no pixel is finer than :data:`MIN_PITCH_RAD`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from gazelayer import optics
from gazelayer.errors import CostError

__all__ = [
    "Cost",
    "env_limit",
    "counts_in_words",
    "CostError",
    "DEFAULT_MAX_BYTES",
    "MAX_MEMORY_ENV",
    "ACCOMMODATION_DPT",
    "PUPIL_M",
    "MAX_SCENE_DPT",
    "MIN_PITCH_RAD",
    "default_max_bytes",
    "parse_bytes",
    "format_bytes",
    "check",
    "SLACK",
    "CPU_CHUNK_ELEMENTS",
    "CPU_FFT_CHUNK_ELEMENTS",
    "DEVICE_CHUNK_ELEMENTS",
    "TRANSFER_CACHE_BYTES",
    "FFT_BUDGET",
    "CELL_PX",
    "CELL_COC_CAP_PX",
    "cell_side",
    "cell_measure",
    "signed_coc_px",
    "fourier_grid",
    "depth_bin_dpt",
    "depth_layer_count",
    "scene_cost",
    "SCENE_BYTES",
    "SCENE_BYTES_PER_PX",
    "focal_stack_cost",
    "disc_blur_cost",
    "MAX_PUPIL_SIDE",
    "pupil_grid_views",
    "check_pupil_side",
    "patterns_cost",
    "plus_patterns",
    "FOCUS_BYTES_PER_PX",
    "cone_box_px",
    "focus_cost",
    "stack_depths_cost",
]

DEFAULT_MAX_BYTES = 8 * 2**30
"""The default limit on one call's memory: 8 GiB, a third of this 24 GB machine, which several
users share; ``gazelayer --max-memory`` or ``max_bytes=`` raise or lower it."""

MAX_MEMORY_ENV = "GAZELAYER_MAX_MEMORY"
"""The environment variable that sets :func:`default_max_bytes` (``gazelayer --max-memory`` sets it
for the command and every process it starts)."""

ACCOMMODATION_DPT = (0.0, 10.0)
"""The range an eye accommodates over (dpt): from infinity to the near point of a young adult (10
cm). Focus distances outside it are not a viewing condition."""

PUPIL_M = (1e-3, 9e-3)
"""Pupil diameters an eye has (m): 1 mm (bright light, the smallest) to 9 mm (dark-adapted)."""

MAX_SCENE_DPT = 20.0
"""The nearest depth a scene may have (dpt): 5 cm from the eye, half the near point. A depth map
beyond it is almost always in the wrong unit (millimetres or metres read as diopters)."""

MIN_PITCH_RAD = math.radians(0.1 / 60)
"""The finest pixel pitch a scene may have (rad): 0.1 arcmin, a tenth of what the eye resolves
(blur kernels grow as ``1 / pitch``: a field of 1e-300 deg would ask for kernels wider than the
universe)."""


def counts_in_words(counts: dict) -> str:
    """Counts by name in words, for messages: ``{"depth_layers": 95, "fft_px": 360.0}`` gives
    ``depth layers 95, fft px 360``."""
    parts = []
    for key, value in counts.items():
        v = f"{value:.4g}" if isinstance(value, float) else f"{value}"
        parts.append(f"{key.replace('_', ' ')} {v}")
    return ", ".join(parts)


@dataclass(frozen=True)
class Cost:
    """What one call will allocate.

    Attributes:
        what: the computation, for messages (``"focal stack"``, ``"forward model"``, ``"NTF"``).
        bytes: its peak memory (bytes): every buffer it holds at once, at the largest step.
        counts: the sizes that drive it, by name (``depth_layers``, ``slices``, ``pupil_views``,
            ``blur_px``, ``fft_px``, ...), for messages.
        hint: what to change when it is too large (a sentence, or ``""``).
    """

    what: str
    bytes: int
    counts: dict = field(default_factory=dict)
    hint: str = ""

    def words(self) -> str:
        """The counts in words, e.g. ``depth layers 28572, blur px 1.429e+04``."""
        return counts_in_words(self.counts)

    def __add__(self, other: Cost) -> Cost:
        """Two computations held at once (the bytes add; the counts of both are kept)."""
        counts = {**self.counts, **{k: v for k, v in other.counts.items() if k not in self.counts}}
        return Cost(f"{self.what} + {other.what}", self.bytes + other.bytes, counts, self.hint or other.hint)

    @staticmethod
    def peak(*costs: Cost) -> Cost:
        """Computations one after another: the largest."""
        return max(costs, key=lambda c: c.bytes)


_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def parse_bytes(text: str | int | float) -> int:
    """``"8G"``, ``"512M"``, ``"1.5g"``, ``"2GiB"``, ``"3000000"`` -> bytes (powers of 1024).

    Raises:
        ValueError: not a positive, finite size.
    """
    if isinstance(text, bool):
        raise ValueError(f"a memory size must be like 8G or 512M, got {text!r}")
    if isinstance(text, (int, float)):
        value, unit = float(text), ""
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", str(text))
        if m is None:
            raise ValueError(f"a memory size must be like 8G or 512M, got {text!r}")
        value, unit = float(m.group(1)), m.group(2).lower()
    n = value * _UNITS[unit]
    if not (math.isfinite(n) and n >= 1):
        raise ValueError(f"a memory size must be at least 1 byte, got {text!r}")
    return int(min(n, 2**62))


def format_bytes(n: float) -> str:
    """``8589934592`` -> ``8 GiB``, ``1.5e12`` -> ``1.36 TiB`` (three significant digits)."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def default_max_bytes() -> int:
    """The limit when a call is given none: ``$GAZELAYER_MAX_MEMORY`` (:func:`parse_bytes`), else
    :data:`DEFAULT_MAX_BYTES`.

    Raises:
        ValueError: the variable is set to something that is not a size.
    """
    return env_limit(MAX_MEMORY_ENV, parse_bytes, DEFAULT_MAX_BYTES)


def env_limit(variable: str, parse, default):
    """The limit in ``$variable`` read by ``parse``, or ``default`` when it is unset or blank
    (:func:`default_max_bytes`, :func:`gazelayer.time_cost.default_max_seconds`).

    Raises:
        ValueError: ``parse`` refused the variable's value (the message names the variable).
    """
    text = os.environ.get(variable)
    if text is None or not text.strip():
        return default
    try:
        return parse(text)
    except ValueError as exc:
        raise ValueError(f"${variable}: {exc}") from None


def check(cost: Cost, max_bytes: int | None = None) -> Cost:
    """``cost`` if it fits ``max_bytes`` (default :func:`default_max_bytes`), else :class:`CostError`.

    The message gives the estimate, what drives it, the limit and how to change either, e.g.
    ``focal stack: needs about 31 GiB (28572 depth layers, blur up to 14286 px, ...), more than
    the limit of 8 GiB. ...``.
    """
    limit = default_max_bytes() if max_bytes is None else int(max_bytes)
    if limit < 1:
        raise ValueError(f"max_bytes must be a positive number of bytes, got {max_bytes!r}")
    if cost.bytes <= limit:
        return cost
    raise CostError(
        f"{cost.what}: needs about {format_bytes(cost.bytes)} ({cost.words()}), more than the limit of "
        f"{format_bytes(limit)}."
        + (f" {cost.hint}" if cost.hint else "")
        + f" The limit is max_bytes= or gazelayer --max-memory (${MAX_MEMORY_ENV})."
    )


# ----------------------------------------------------------------------------------------------
# the sizes the numerics use (render and layers size their work with these)

#: Sampled values (views x channels x pixels) per ``grid_sample`` call on the CPU (16 MiB per
#: tensor: a few views at 256 px; larger calls gain nothing single-threaded, and far fewer
#: thread synchronisations than tiny ones on a busy machine).
CPU_CHUNK_ELEMENTS = 1 << 22
#: The same on accelerators, where few large calls are fastest (bounded to ~128 MiB per tensor);
#: there also the accurate forward model's complex values per chunk of views.
DEVICE_CHUNK_ELEMENTS = 1 << 25
#: The accurate forward model's complex values per chunk of views on the CPU (:mod:`gazelayer.layers`):
#: 1 MiB of complex64, one core's L2 cache here, so one filter of three channels at 256 px. A
#: batched inverse transform larger than the cache took about twice as long per plane (one
#: thread, 288 x 288: 15 planes in one call 13.9 ms, in pieces of 3 planes 6.4 ms), and Eq. 2
#: took 1.3-1.8x as long with chunks of 1 << 22 values (docs/performance/accurate-eye.md).
CPU_FFT_CHUNK_ELEMENTS = 1 << 17
#: The accurate forward model keeps every filter of its slices (and its adjoint, the conjugate
#: times the pair weight) as a 2-D transfer function while they take at most these bytes in all;
#: beyond, it builds each chunk's from the separable cell factors per call (:mod:`gazelayer.layers`).
TRANSFER_CACHE_BYTES = 1 << 28
#: Complex elements of one batched FFT product of the renderer (:mod:`gazelayer.render`; bounds
#: the memory of one step, ~256 MiB).
FFT_BUDGET = 1 << 25

#: Target width of a pupil cell, as the geometric mean of the two layers' circles of confusion
#: across it, in pixels of each layer (capped at :data:`CELL_COC_CAP_PX`).
CELL_PX = 0.5
#: Circles of confusion above this (pixels) count as this much in :func:`cell_side`: the blurred
#: patterns' gradients fall like ``1 / CoC`` beyond it, and with them the cells' error.
CELL_COC_CAP_PX = 4.0

_F32, _F64, _C64 = 4, 8, 8  # bytes per float32, float64 and complex64 value

SLACK = 1.25
"""Every estimate is the modelled buffers times this: the allocator's rounding and the small
temporaries not modelled (measured peaks came to 0.77-1.1 of the modelled buffers,
``tests/test_cost.py``)."""


def cell_measure(front_coc_px: float, back_coc_px: float) -> float:
    """The geometric mean (px) of two circles of confusion, each capped at :data:`CELL_COC_CAP_PX`:
    what :func:`cell_side` divides by the cells' size (and what the accurate eye compares to choose
    its frame, :func:`gazelayer.layers.relative.relative_measures`)."""
    from gazelayer.checks import real_number

    c1 = min(real_number("front_coc_px", front_coc_px, nonnegative=True), CELL_COC_CAP_PX)
    c2 = min(real_number("back_coc_px", back_coc_px, nonnegative=True), CELL_COC_CAP_PX)
    return math.sqrt(c1 * c2)


def cell_side(front_coc_px: float, back_coc_px: float, cell_px: float | None = None) -> int:
    """Pupil cells per side of the accurate model for circles of confusion of ``front_coc_px`` and
    ``back_coc_px`` pixels (each in its own layer's pixels): ``ceil(sqrt(c1 c2) / cell_px)`` with
    each ``c`` capped at :data:`CELL_COC_CAP_PX` (:func:`cell_measure`), at least 1 (one cell when
    either layer is in focus: then the model is exact). ``cell_px`` defaults to :data:`CELL_PX`.
    In the frame that moves with one layer (:mod:`gazelayer.layers.relative`) the two arguments
    are the layers' difference and the reference layer's circle."""
    from gazelayer.checks import real_number

    size = CELL_PX if cell_px is None else real_number("cell_px", cell_px, positive=True)
    return max(1, math.ceil(cell_measure(front_coc_px, back_coc_px) / size - 1e-9))


def signed_coc_px(
    pupil_m: float, fov_rad: float, layer_hw, retina_hw, depth_dpt: float, focus_dpt: float
) -> tuple[float, float]:
    """Signed circle of confusion ``(y, x)`` in pixels of a layer of ``layer_hw`` covering the
    retina's field (``fov_rad`` across ``retina_hw``): ``pupil (D - D_f) / pitch`` (docs/design.md
    "The optics" 1)."""
    py = fov_rad * retina_hw[0] / retina_hw[1] / layer_hw[0]
    px = fov_rad / layer_hw[1]
    s = pupil_m * (depth_dpt - focus_dpt)
    return s / py, s / px


def fourier_grid(hw, max_coc_px: float) -> tuple[int, tuple[int, int]]:
    """``(pad, (Fh, Fw))``: the replicate padding (px per side) and FFT size of the accurate
    forward model's Fourier grid over a retina of ``hw`` for blurs up to ``max_coc_px`` pixels
    (:func:`gazelayer.optics.blur_margin_px`, :func:`gazelayer.optics.fft_length`)."""
    pad = optics.blur_margin_px(max_coc_px)
    return pad, (optics.fft_length(int(hw[0]) + 2 * pad), optics.fft_length(int(hw[1]) + 2 * pad))


def depth_bin_dpt(pitch_rad: float, pupil_m: float, layer_px: float) -> float:
    """The renderer's depth-layer thickness (dpt): ``layer_px`` pixels of circle of confusion."""
    return layer_px * pitch_rad / pupil_m


def depth_layer_count(far_dpt: float, near_dpt: float, bin_dpt: float) -> int:
    """The most depth layers the renderer cuts a depth map spanning ``far_dpt..near_dpt`` into
    (bins of ``bin_dpt``; empty bins are skipped, so this is an upper bound)."""
    return int(math.floor(near_dpt / bin_dpt) - math.floor(far_dpt / bin_dpt)) + 1


#: The finest pupil grid the forward model lays out, cells (or Eq. 1 points) per side: a cell of
#: 31 um on a 4 mm pupil. The cell sides the models choose themselves stay far below it
#: (:func:`cell_side` caps the circles of confusion at :data:`CELL_COC_CAP_PX`); only an
#: explicit ``n_side`` or a tiny ``cell_px`` reaches it, and laying out a finer grid alone takes
#: minutes to hours (``pupil_cells(10000)``).
MAX_PUPIL_SIDE = 128


def pupil_grid_views(side: int) -> int:
    """An upper bound on the pupil cells of an ``side x side`` grid that meet the pupil disc (those
    within half a diagonal of its circle), counted without building the grid."""
    return min(side * side, math.ceil(math.pi * (side / 2 + math.sqrt(0.5)) ** 2))


def check_pupil_side(side: int, what: str = "forward model") -> None:
    """Refuse a pupil grid finer than :data:`MAX_PUPIL_SIDE` per side, before it is laid out.

    Raises:
        CostError: naming the side and the pupil views it asks for (a bound,
            :func:`pupil_grid_views`).
    """
    if side > MAX_PUPIL_SIDE:
        raise CostError(
            f"{what}: a pupil grid of {side} per side (pupil views {pupil_grid_views(side)}, a bound) is finer "
            f"than the {MAX_PUPIL_SIDE} per side the forward model lays out. A smaller n_side, or the "
            "default cells (n_side=None), is enough: the accurate eye is exact for one in-focus layer."
        )


def _depth_hint(far_dpt: float, near_dpt: float) -> str:
    return (
        f"The depths span {far_dpt:.4g}-{near_dpt:.4g} dpt: are they in diopters? Fewer or nearer focus "
        "distances, a smaller image or a smaller pupil cost less."
    )


# ----------------------------------------------------------------------------------------------
# what a call allocates


def _eye(eye) -> optics.EyeModel:
    if not isinstance(eye, optics.EyeModel):
        raise ValueError(f"eye must be an EyeModel, got {type(eye).__name__}")
    return eye


def _blur_bytes(channels: int, window_hw, n_diameters: int, r: int) -> tuple[int, tuple[int, int]]:
    """Peak bytes of :mod:`gazelayer.render`'s Fourier-domain blur of a ``(channels, h + 2r, w + 2r)``
    window by ``n_diameters`` discs: the padded window, its spectrum, one batch of transfer
    functions, products and inverse transforms (at most :data:`FFT_BUDGET` complex values, or one
    diameter's), and the ``(n, channels, h, w)`` result. Also returns the FFT size."""
    hp, wp = int(window_hw[0]) + 2 * r, int(window_hw[1]) + 2 * r
    fh, fw = optics.fft_length(hp), optics.fft_length(wp)
    k = fw // 2 + 1
    step = max(1, min(n_diameters, FFT_BUDGET // (channels * fh * k)))
    window = 2 * _F32 * channels * fh * fw  # the window and its padded copy
    spectrum = _C64 * channels * fh * k
    # per diameter: its transfer function (and the float64 temporaries that compute it); per
    # channel: the product with the spectrum, the inverse transform's own copy of it, the result
    batch = step * fh * k * (6 * 8 + _F32) + step * channels * fh * (2 * _C64 * k + _F32 * fw)
    out = _F32 * n_diameters * channels * int(window_hw[0]) * int(window_hw[1])
    return window + spectrum + batch + out, (fh, fw)


SCENE_BYTES = 64 * 2**20
"""Fixed memory of building a scene by name (its textures, the ray caster's set-up), bytes."""
SCENE_BYTES_PER_PX = 320
"""Memory per pixel of building a scene by name (the ray caster's per-pixel rays and hits):
measured 55-266 B/px at 512 px (hall the most), 156-1004 at 256 px where the fixed part weighs
in (``tests/test_cost.py``)."""


def scene_cost(n_px: int) -> Cost:
    """What building a scene by name of ``n_px`` pixels across takes (:func:`gazelayer.scene.named`:
    ray casting the built-ins, resampling the Middlebury pair): :data:`SCENE_BYTES` plus
    :data:`SCENE_BYTES_PER_PX` per pixel."""
    n = int(n_px)
    return Cost(
        "the scene",
        int(SCENE_BYTES + SCENE_BYTES_PER_PX * n * n),
        {"image_px": f"{n}x{n}"},
        "A smaller --size costs less.",
    )


def focal_stack_cost(
    shape_hw,
    depth_range_dpt: tuple[float, float],
    focus_dpt: Sequence[float],
    pitch_rad: float,
    eye: optics.EyeModel,
    layer_px: float = 0.5,
) -> Cost:
    """What :func:`gazelayer.render.focal_stack` allocates for a scene of ``shape_hw = (H, W)``
    pixels of ``pitch_rad`` (rad) whose depths span ``depth_range_dpt = (far, near)`` (dpt), at the
    ``N`` distances ``focus_dpt`` (dpt), seen by ``eye`` (an :class:`gazelayer.optics.EyeModel`:
    its pupil sets the blurs); ``layer_px`` as in the renderer.

    The stack's accumulators (``(N, 4, H, W)``), the depth bins, and at its largest depth layer
    (taken to cover the whole image: an upper bound) the layer's padded window, its Fourier-domain
    blurs (:func:`gazelayer.optics.blur_margin_px` of the largest circle of confusion) and the
    compositing's temporaries; then the final normalisation. Counts: ``depth_layers`` (an upper
    bound), ``slices``, ``blur_px`` (the largest circle of confusion), ``fft_px``.
    """
    h, w = (int(v) for v in shape_hw)
    far, near = (float(v) for v in depth_range_dpt)
    focus = [float(f) for f in focus_dpt]
    n = len(focus)
    pupil_m = _eye(eye).pupil_m
    bins = depth_layer_count(far, near, depth_bin_dpt(pitch_rad, pupil_m, layer_px))
    blur = pupil_m * max(max(abs(near - f), abs(f - far)) for f in focus) / pitch_rad
    r = optics.blur_margin_px(blur)
    hw = h * w
    persistent = _F32 * 4 * n * hw + 8 * 3 * hw + min(bins, 1 << 16) * (h + w)
    window = 9 * _F32 * (h + 2 * r) * (w + 2 * r)  # the layer's mask, premultiplied colour, padding
    blur_bytes, (fh, fw) = _blur_bytes(4, (h, w), n, r)
    composite = 12 * _F32 * n * hw
    final = 8 * _F32 * n * hw
    peak = persistent + max(window + blur_bytes, _F32 * 4 * n * hw + composite, final)
    return Cost(
        "focal stack",
        int(SLACK * peak),
        {"depth_layers": bins, "slices": n, "blur_px": blur, "fft_px": max(fh, fw), "image_px": f"{w}x{h}"},
        _depth_hint(far, near),
    )


def disc_blur_cost(shape, diameter_px: float) -> Cost:
    """What :func:`gazelayer.render.disc_blur` allocates for an image of ``shape`` (``(C, H, W)`` or
    ``(N, C, H, W)``) blurred by a disc of ``diameter_px`` pixels."""
    *lead, h, w = (int(v) for v in shape)
    channels = math.prod(lead)
    r = optics.blur_margin_px(diameter_px)
    blur_bytes, (fh, fw) = _blur_bytes(channels, (h, w), 1, r)
    return Cost(
        "disc blur",
        int(SLACK * (blur_bytes + _F32 * channels * h * w)),
        {"blur_px": float(diameter_px), "fft_px": max(fh, fw), "image_px": f"{w}x{h}"},
        "A smaller blur or image costs less.",
    )


def patterns_cost(front_hw, back_hw, channels: int = 3, copies: int = 8) -> Cost:
    """The front pattern's memory beyond what the forward model's cost already counts: the model
    holds its images on the back grid (:meth:`gazelayer.layers.StackModel.cost`), so a front grid up to the back's
    size costs nothing more; a larger one costs ``copies`` float32 sets of its excess pixels (the
    iterates, the previous ones, the momentum's extrapolations, the ratios). A front grid given as
    ``front_px = 100000`` asks for 120 GB per copy: refused, before anything is allocated."""
    fh, fw = (int(v) for v in front_hw)
    bh, bw = (int(v) for v in back_hw)
    n = int(copies) * int(channels) * max(0, fh * fw - bh * bw)
    return Cost(
        "the patterns",
        int(SLACK * _F32 * n),
        {"front_px": f"{fw}x{fh}", "back_px": f"{bw}x{bh}"},
        "A front panel of at most the back's resolution (front_px) costs less.",
    )


FOCUS_BYTES_PER_PX = 72
"""Memory per pixel of the gaze cone's box in the focus estimate (its distances, mask, weights,
depth bins and their sort, float64 and int64): measured 50 B/px at 2000^2 px and 45 deg."""


def cone_box_px(shape_hw, cone_rad: float, pitch_rad: float) -> int:
    """Pixels of the box around a gaze cone of half-angle ``cone_rad`` (rad) on a ``(H, W)`` map of
    ``pitch_rad`` (rad) pixels, clipped to the map (what :func:`gazelayer.focus.gaze_set` reads)."""
    h, w = (int(v) for v in shape_hw)
    side = 2 * math.ceil(float(cone_rad) / float(pitch_rad)) + 1
    return min(h, side) * min(w, side)


def focus_cost(shape_hw, box_px: int) -> Cost:
    """What :func:`gazelayer.focus.estimate_focus` allocates on a ``(H, W)`` depth map whose gaze
    cone's box holds ``box_px`` pixels (:func:`cone_box_px`): :data:`FOCUS_BYTES_PER_PX` per box
    pixel and the joint depth map."""
    h, w = (int(v) for v in shape_hw)
    return Cost(
        "focus estimate",
        int(SLACK * (FOCUS_BYTES_PER_PX * int(box_px) + 2 * _F32 * h * w)),
        {"cone_px": int(box_px), "image_px": f"{w}x{h}"},
        "A smaller depth map or a smaller accuracy (cone) costs less.",
    )


def plus_patterns(needed: Cost, front_hw, back_hw, channels: int = 3) -> Cost:
    """``needed`` (a decomposition's :class:`Cost`) with its patterns (:func:`patterns_cost`) held
    beside it, under ``needed``'s name; the hint is the patterns' when they are the larger part."""
    p = patterns_cost(front_hw, back_hw, channels)
    if p.bytes == 0:
        return needed
    hint = p.hint if p.bytes > needed.bytes else needed.hint
    return Cost(needed.what, needed.bytes + p.bytes, {**needed.counts, **p.counts}, hint)


def stack_depths_cost(near_dpt: float, far_dpt: float, spacing_dpt: float) -> Cost:
    """What :func:`gazelayer.render.stack_depths` allocates: ``ceil((near - far) / spacing) + 1``
    focus distances, float64 then float32 (a spacing of 1e-12 dpt over 1.5 dpt asks for 12 TB)."""
    steps = math.ceil((float(near_dpt) - float(far_dpt)) / float(spacing_dpt) - 1e-9) + 1
    return Cost(
        "focus distances",
        int(SLACK * 3 * _F64 * min(steps, 2**60)),
        {"slices": steps, "spacing_dpt": float(spacing_dpt)},
        "A larger spacing_dpt (the paper's is 0.1 dpt) gives fewer slices.",
    )
