"""The time a computation will take, known before it is made, and the limit on it.

:mod:`gazelayer.cost` bounds memory; this module bounds time the same way. An estimate is the
work's counts (FFTs of a given size, elements touched, pixels ray cast, captures simulated) times
**per-operation throughputs measured once per machine** (:func:`throughput`):

* ``fft_s``: seconds per ``n log2 n`` of one real 2-D FFT of ``n`` float32 values (forward or
  inverse; measured on ``(4, 192, 192)``);
* ``pointwise_s``: seconds per float32 element of an element-wise product-and-sum (``addcmul``
  on 4 Mi elements), what the compositing, products and clamps cost;
* ``scene_s_per_px``: seconds per pixel of building a scene by name (ray casting ``hall`` at
  64 px, after a warm-up).

**The cache.** The throughputs are measured on first use (about half a second) and kept in
``$GAZELAYER_CACHE_DIR/throughput.json`` (else ``$XDG_CACHE_HOME/gazelayer/throughput.json``, else
``~/.cache/gazelayer/throughput.json``), written atomically. An entry is keyed by the machine and
the software that runs the work (:func:`machine_key`: CPU model, CPU count, torch version, torch's
thread count, the device type and :data:`MODEL_VERSION`), so a new CPU, torch or thread count
measures again; an entry older than :data:`MAX_AGE_S` (30 days) is measured again; deleting the
file, or bumping :data:`MODEL_VERSION` when the models below change, invalidates every entry.
Measured on a busy machine, the throughputs are lower, and the estimates conservative.

**The models** (:func:`focal_stack_seconds`, :func:`forward_seconds`, :func:`ntf_seconds`,
:func:`scene_seconds`, :func:`focus_seconds`) count the operations the numerics perform, from the
same sizing functions they use (:mod:`gazelayer.cost`), with one structural factor each
(:data:`FACTORS`) fitted once on the development machine against measured runs
(``benchmarks/bench_time_estimates.py`` prints estimate beside measured for a table of
configurations).

:func:`check_seconds` refuses an estimate above the limit with a
:class:`~gazelayer.errors.CostError` naming the counts that drive the time: the caller's
``max_seconds``, else ``$GAZELAYER_MAX_SECONDS`` (what ``gazelayer COMMAND --max-seconds`` sets,
so that it reaches worker processes), else :data:`DEFAULT_MAX_SECONDS`.
"""

from __future__ import annotations

import bisect
import functools
import hashlib
import json
import math
import os
import pathlib
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from gazelayer import atomic, cost, optics
from gazelayer.errors import CostError

__all__ = [
    "Seconds",
    "Throughput",
    "MODEL_VERSION",
    "MAX_AGE_S",
    "MAX_SECONDS_ENV",
    "CACHE_DIR_ENV",
    "DEFAULT_MAX_SECONDS",
    "FACTORS",
    "parse_seconds",
    "default_max_seconds",
    "check_seconds",
    "cache_path",
    "machine_key",
    "measure",
    "throughput",
    "op_seconds",
    "fft_seconds",
    "pointwise_seconds",
    "scene_seconds",
    "focal_stack_seconds",
    "forward_seconds",
    "ntf_seconds",
    "focus_seconds",
    "PNG_S_PER_PX",
    "FIGURE_S_PER_PANEL",
    "images_seconds",
    "sheet_seconds",
]

MODEL_VERSION = 1
"""Bumped when the measured operations or the models change: every cached entry is then stale."""
MAX_AGE_S = 30 * 86400.0
"""A cached measurement older than this (s) is taken again."""
MAX_SECONDS_ENV = "GAZELAYER_MAX_SECONDS"
"""The environment variable that sets :func:`default_max_seconds` (``--max-seconds`` sets it for
the command and the processes it starts); ``none`` means no limit."""
CACHE_DIR_ENV = "GAZELAYER_CACHE_DIR"
"""The environment variable naming the folder of the throughput cache."""
DEFAULT_MAX_SECONDS = 600.0
"""The limit on one call's estimated time when none is given (s): ten minutes."""

FACTORS = {
    "focal_stack": 1.0,
    "forward": 1.0,
    "ntf_iteration": 0.5,
    "focus": 1.0,
}
"""Structural factors of the models: measured time over modelled operations, fitted once on the
development machine (``benchmarks/bench_time_estimates.py``). They hold what the counts leave out
(Python overhead per call, temporaries, memory traffic beyond the FFTs)."""


PNG_S_PER_PX = 3e-8
"""Seconds per pixel of encoding and writing an 8-bit RGB PNG (OpenCV, matplotlib): 10-30 ns/px
measured at 64-512 px."""
FIGURE_S_PER_PANEL = 0.06
"""Seconds of CPU per panel of a matplotlib contact sheet (its layout and rendering): measured
0.053 s/panel for 5-41 panels of 64 px images."""

# ----------------------------------------------------------------------------------------------
# estimates and the limit


@dataclass(frozen=True)
class Seconds:
    """What one computation will take.

    Attributes:
        what: the computation, for messages.
        seconds: its estimated wall time (s).
        counts: the sizes that drive it, by name, for messages.
        hint: what to change when it is too long (a sentence, or ``""``).
    """

    what: str
    seconds: float
    counts: dict = field(default_factory=dict)
    hint: str = ""

    def words(self) -> str:
        """The counts in words, e.g. ``slices 200, depth layers 95, fft px 360``."""
        return cost.counts_in_words(self.counts)

    def __add__(self, other: Seconds) -> Seconds:
        """Two computations one after the other: the times add; the counts of both are kept."""
        counts = {**self.counts, **{k: v for k, v in other.counts.items() if k not in self.counts}}
        return Seconds(
            f"{self.what} + {other.what}", self.seconds + other.seconds, counts, self.hint or other.hint
        )

    def times(self, n: int, name: str) -> Seconds:
        """``n`` of this computation one after the other (``name``: the count's name, e.g.
        ``fixations``)."""
        return Seconds(f"{n} x {self.what}", self.seconds * int(n), {name: int(n), **self.counts}, self.hint)

    @staticmethod
    def total(what: str, parts: Sequence[Seconds], hint: str = "") -> Seconds:
        """Several computations one after another, under one name."""
        counts: dict = {}
        for p in sorted(parts, key=lambda p: -p.seconds):  # the counts of the longest part first
            counts.update({k: v for k, v in p.counts.items() if k not in counts})
        return Seconds(
            what, sum(p.seconds for p in parts), counts, hint or next((p.hint for p in parts if p.hint), "")
        )


def parse_seconds(text: str | float | int | None) -> float | None:
    """``"60"``, ``"1.5"``, ``"none"`` -> seconds (``None``: no limit).

    Raises:
        ValueError: not a positive, finite number of seconds, or ``none``.
    """
    if text is None:
        return None
    if isinstance(text, str) and text.strip().lower() in ("none", "inf", "unlimited"):
        return None
    try:
        value = float(text) if not isinstance(text, bool) else math.nan
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"a time limit must be a positive number of seconds or 'none', got {text!r}")
    return value


def default_max_seconds() -> float | None:
    """The limit when a call is given none: ``$GAZELAYER_MAX_SECONDS`` (:func:`parse_seconds`;
    ``none``: no limit), else :data:`DEFAULT_MAX_SECONDS`.

    Raises:
        ValueError: the variable is set to something that is not a time.
    """
    return cost.env_limit(MAX_SECONDS_ENV, parse_seconds, DEFAULT_MAX_SECONDS)


def _format_seconds(s: float) -> str:
    if s >= 86400 * 365:
        return f"{s / (86400 * 365):.3g} years"
    if s >= 86400:
        return f"{s / 86400:.3g} days"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def check_seconds(
    estimate: Seconds, max_seconds: float | None = None, *, option: str = "--max-seconds"
) -> Seconds:
    """``estimate`` if it fits ``max_seconds`` (default :func:`default_max_seconds`; ``None`` there:
    no limit), else :class:`CostError` naming the estimate, the counts that drive it and the
    limit, e.g. ``render: would take about 6.2 min (200 slices, 95 depth layers, ...), more than
    the limit of 60 s. ...``."""
    limit = default_max_seconds() if max_seconds is None else parse_seconds(max_seconds)
    if limit is None or estimate.seconds <= limit:
        return estimate
    raise CostError(
        f"{estimate.what}: would take about {_format_seconds(estimate.seconds)} ({estimate.words()}), "
        f"more than the limit of {_format_seconds(limit)}."
        + (f" {estimate.hint}" if estimate.hint else "")
        + f" The limit is {option} (${MAX_SECONDS_ENV})."
    )


# ----------------------------------------------------------------------------------------------
# the throughputs, measured once per machine


@dataclass(frozen=True)
class Throughput:
    """Per-operation costs of this machine (see the module docstring).

    Attributes:
        fft_s: seconds per ``n log2 n`` of one real 2-D FFT of ``n`` values.
        pointwise_s: seconds per float32 element of an element-wise product-and-sum.
        scene_s_per_px: seconds per pixel of building a scene by name.
        key: the :func:`machine_key` it was measured under.
        measured_at: when (seconds since the epoch).
    """

    fft_s: float
    pointwise_s: float
    scene_s_per_px: float
    key: str = ""
    measured_at: float = 0.0


def cache_path() -> pathlib.Path:
    """The throughput cache's file (see the module docstring)."""
    base = os.environ.get(CACHE_DIR_ENV)
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "gazelayer")
    return pathlib.Path(base) / "throughput.json"


@functools.lru_cache(maxsize=1)
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_key(device_type: str = "cpu") -> str:
    """What the cache is keyed by: a short hash of the CPU model, the CPU count, the torch version,
    torch's thread count, ``device_type`` and :data:`MODEL_VERSION`."""
    parts = [
        _cpu_model(),
        str(os.cpu_count()),
        torch.__version__,
        str(torch.get_num_threads()),
        device_type,
        str(MODEL_VERSION),
    ]
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def _best(fn, repeats: int = 7) -> float:
    """The best of ``repeats`` runs of ``fn`` after a warm-up, each the smaller of its wall and CPU
    time (a busy machine inflates the wall time; threads add up in the CPU time)."""
    fn()
    best = math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - t0, time.process_time() - c0)
    return best


def measure(device_type: str = "cpu") -> Throughput:
    """Measure this machine's throughputs now (about half a second on a CPU; the best of five
    runs each, so that a busy moment does not inflate them)."""
    from gazelayer import scene

    dev = torch.device(device_type)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    with torch.no_grad():
        x = torch.rand(4, 192, 192, device=dev)
        spec = torch.fft.rfft2(x)

        def fft():
            torch.fft.irfft2(torch.fft.rfft2(x) * spec, s=x.shape[-2:])
            sync()

        n = 192 * 192
        fft_s = _best(fft) / (2 * 4 * n * math.log2(n))
        a, b, c = (torch.rand(1 << 22, device=dev) for _ in range(3))

        def pointwise():
            torch.addcmul(a, b, c)
            sync()

        pointwise_s = _best(pointwise) / (1 << 22)
        scene.named("hall", 16)  # its textures and tables, built once
        scene_s = _best(lambda: scene.named("hall", 64), repeats=2) / (64 * 64)
    return Throughput(fft_s, pointwise_s, scene_s, machine_key(device_type), time.time())


@functools.lru_cache(maxsize=8)
def _cached(key: str, device_type: str) -> Throughput:
    path = cache_path()
    entries: dict = {}
    try:
        entries = json.loads(path.read_text())
        entry = entries.get(key)
        if isinstance(entry, dict) and time.time() - float(entry.get("measured_at", 0)) < MAX_AGE_S:
            t = Throughput(**entry)  # a foreign entry raises TypeError: measured again
            if all(math.isfinite(v) and v > 0 for v in (t.fft_s, t.pointwise_s, t.scene_s_per_px)):
                return t
    except (OSError, ValueError, TypeError):
        entries = {}
    t = measure(device_type)
    entries = entries if isinstance(entries, dict) else {}
    entries[key] = t.__dict__
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_text(path, json.dumps(entries, indent=1) + "\n")
    except OSError:
        pass  # a read-only home: measured again by the next process, never wrong
    return t


def op_seconds(name: str, run, device_type: str = "cpu") -> float:
    """Seconds of one run of a composite operation ``name`` (e.g. ``"calibrate: simulated capture"``),
    measured once per machine by calling ``run()`` (once, after nothing else: its first run is the
    measurement) and kept in the same cache as the throughputs, under :func:`machine_key` and
    ``name`` (invalidated the same way). For operations whose cost is a fixed size (a simulated
    camera's frame), not a count."""
    key = f"{machine_key(device_type)}:{name}"
    path = cache_path()
    try:
        entries = json.loads(path.read_text())
        entry = entries.get(key) if isinstance(entries, dict) else None
        if isinstance(entry, dict) and time.time() - float(entry.get("measured_at", 0)) < MAX_AGE_S:
            value = float(entry["seconds"])
            if math.isfinite(value) and value > 0:
                return value
    except (OSError, ValueError, TypeError, KeyError):
        entries = {}
    t0, c0 = time.perf_counter(), time.process_time()
    run()
    # the smaller of wall and CPU time: what it takes unloaded (on a busy machine the wall time is
    # inflated by others' work; with several threads the CPU time is the sum of theirs)
    value = max(min(time.perf_counter() - t0, time.process_time() - c0), 1e-6)
    entries = entries if isinstance(entries, dict) else {}
    entries[key] = {"seconds": value, "measured_at": time.time()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_text(path, json.dumps(entries, indent=1) + "\n")
    except OSError:
        pass
    return value


def throughput(device_type: str = "cpu") -> Throughput:
    """This machine's :class:`Throughput` for ``device_type``: from the cache if a fresh entry for
    :func:`machine_key` is there, else measured now and cached (once per process too)."""
    return _cached(machine_key(device_type), device_type)


# ----------------------------------------------------------------------------------------------
# the models


def fft_seconds(hw: Sequence[int], count: float, t: Throughput | None = None) -> float:
    """Seconds of ``count`` real 2-D FFTs of ``hw = (h, w)`` values."""
    t = t or throughput()
    n = max(2, int(hw[0]) * int(hw[1]))
    return float(count) * n * math.log2(n) * t.fft_s


def pointwise_seconds(elements: float, t: Throughput | None = None) -> float:
    """Seconds of touching ``elements`` float32 values element-wise once."""
    t = t or throughput()
    return float(elements) * t.pointwise_s


def scene_seconds(n_px: int, t: Throughput | None = None) -> Seconds:
    """Building a scene by name at ``n_px`` pixels across (ray casting)."""
    t = t or throughput()
    n = int(n_px)
    return Seconds(
        "the scene", t.scene_s_per_px * n * n + 0.05, {"image_px": f"{n}x{n}"}, "A smaller --size is faster."
    )


def _occupied_layers(depth_dpt: torch.Tensor, bin_dpt: float) -> list[tuple[float, int, int]]:
    """``(mean depth in dpt, box height, box width)`` of every occupied depth layer of the
    renderer's bins (as :func:`gazelayer.render.focal_stack` cuts them; a few passes over the map)."""
    d = depth_dpt.detach().double().cpu()
    h, w = d.shape
    _, bins, counts = torch.unique(torch.floor(d / bin_dpt), return_inverse=True, return_counts=True)
    nb = len(counts)
    sums = torch.zeros(nb, dtype=torch.float64).index_add_(0, bins.reshape(-1), d.reshape(-1))
    one = torch.ones((), dtype=torch.uint8)
    rows = torch.zeros((h, nb), dtype=torch.uint8).scatter_(1, bins, one.expand(h, w))
    cols = torch.zeros((w, nb), dtype=torch.uint8).scatter_(1, bins.t(), one.expand(w, h))
    y0, x0 = rows.argmax(0), cols.argmax(0)
    y1, x1 = h - rows.flip(0).argmax(0), w - cols.flip(0).argmax(0)
    return list(zip((sums / counts).tolist(), (y1 - y0).tolist(), (x1 - x0).tolist()))


_SAMPLED_LAYERS = 512


def focal_stack_seconds(
    shape_hw: Sequence[int],
    depth_range_dpt: tuple[float, float],
    focus_dpt: Sequence[float],
    pitch_rad: float,
    eye: optics.EyeModel,
    layer_px: float = 0.5,
    *,
    depth_dpt: torch.Tensor | None = None,
    layers: Sequence[tuple[float, int, int]] | None = None,
    t: Throughput | None = None,
) -> Seconds:
    """What :func:`gazelayer.render.focal_stack` takes for ``N = len(focus_dpt)`` focus distances
    (the arguments of :func:`gazelayer.cost.focal_stack_cost`). Per depth layer: the forward FFT of
    its four planes, ``4 N`` inverse FFTs of the padded window (:func:`gazelayer.optics.fft_length`
    of the layer's largest blur margin), and the compositing's element-wise passes. With
    ``depth_dpt`` (the map itself) the layers are the occupied bins, at their own depths; without,
    every bin of the range (an upper bound); with ``layers`` (``(depth_dpt, box_h, box_w)`` of each
    layer, as the renderer cut them) those."""
    t = t or throughput()
    h, w = (int(v) for v in shape_hw)
    focus = [float(f) for f in focus_dpt]
    n = len(focus)
    bin_dpt = cost.depth_bin_dpt(pitch_rad, eye.pupil_m, layer_px)
    scale = 1.0
    if layers is not None:
        layers = [(float(d), int(bh), int(bw)) for d, bh, bw in layers]
    elif depth_dpt is not None:
        layers = _occupied_layers(depth_dpt, bin_dpt)
    else:
        far, near = (float(v) for v in depth_range_dpt)
        count = cost.depth_layer_count(far, near, bin_dpt)
        sampled = min(count, _SAMPLED_LAYERS)  # every bin up to this many, else a sample scaled up
        layers = [(far + (near - far) * (i + 0.5) / sampled, h, w) for i in range(sampled)]
        scale = count / sampled
    seconds = 0.0
    sizes: dict[int, int] = {}
    ordered = sorted(focus)
    sharp_dpt = optics.IN_FOCUS_PX * pitch_rad / eye.pupil_m  # nearer the focus: no FFT for it
    for d, bh, bw in layers:
        blur = eye.pupil_m * max(abs(d - ordered[0]), abs(d - ordered[-1])) / pitch_rad
        r = optics.blur_margin_px(blur)
        wh, ww = min(h, bh + 2 * r) + 2 * r, min(w, bw + 2 * r) + 2 * r  # the window, padded
        fh, fw = optics.fft_length(wh), optics.fft_length(ww)
        sizes[fh] = sizes.get(fh, 0) + 1
        moving = n - (
            bisect.bisect_right(ordered, d + sharp_dpt) - bisect.bisect_left(ordered, d - sharp_dpt)
        )
        seconds += fft_seconds((fh, fw), 4 + 4 * moving, t) * (moving > 0)
        seconds += pointwise_seconds(20 * 4 * (n + 1) * wh * ww, t)
    seconds = FACTORS["focal_stack"] * seconds * scale + pointwise_seconds(10 * 4 * n * h * w, t)
    return Seconds(
        "focal stack",
        seconds,
        {
            "slices": n,
            "depth_layers": round(len(layers) * scale),
            "fft_px": max(sizes, default=0),
            "image_px": f"{w}x{h}",
        },
        "Fewer focus distances, a smaller image or a narrower depth range are faster.",
    )


def _counts(model: cost.Cost) -> tuple[int, int, int]:
    """``(pupil views, FFT side, retina pixels)`` from a forward model's :class:`~gazelayer.cost.Cost`."""
    views = int(model.counts.get("pupil_views", 1))
    fft_px = int(model.counts.get("fft_px", 0))
    w, h = (int(v) for v in str(model.counts.get("image_px", "1x1")).split("x"))
    return views, fft_px or max(h, w), h * w


def forward_seconds(model: cost.Cost, channels: int = 3, t: Throughput | None = None) -> Seconds:
    """One ``perceive`` of :mod:`gazelayer.layers`' forward model, from its
    :meth:`gazelayer.layers.StackModel.cost` (its pupil views over all slices and its Fourier grid):
    per view and channel, two products and two inverse FFTs (one per layer), and the sums."""
    t = t or throughput()
    views, fft_px, px = _counts(model)
    s = fft_seconds((fft_px, fft_px), 2 * views * channels, t) + pointwise_seconds(
        8 * views * channels * fft_px * fft_px, t
    )
    return Seconds(
        "forward model",
        FACTORS["forward"] * s,
        {"pupil_views": views, "fft_px": fft_px, **{k: v for k, v in model.counts.items() if k == "slices"}},
        "Fewer pupil views (n_side), fewer slices or a smaller image are faster.",
    )


def ntf_seconds(model: cost.Cost, iterations: int, channels: int = 3, t: Throughput | None = None) -> Seconds:
    """``iterations`` NTF iterations (Eq. 4) on the stack model of :func:`gazelayer.decompose.fit_cost`:
    each updates both layers, and each update maps the perceived stack forward and the ratio's
    numerator and denominator back (three passes of the forward model's size per layer)."""
    one = forward_seconds(model, channels, t)
    s = FACTORS["ntf_iteration"] * 6 * one.seconds * int(iterations)
    return Seconds(
        "NTF",
        s,
        {"iterations": int(iterations), **one.counts},
        "Fewer iterations (counted all: it stops earlier once converged), fewer slices or a smaller "
        "image are faster.",
    )


def focus_seconds(shape_hw: Sequence[int], box_px: int, t: Throughput | None = None) -> Seconds:
    """:func:`gazelayer.focus.estimate_focus` over a ``(H, W)`` depth map whose gaze cone's box
    holds ``box_px`` pixels (:func:`gazelayer.cost.cone_box_px`): its distances, weights and depth
    bins (a sort) over the box, and the map's own passes."""
    t = t or throughput()
    h, w = (int(v) for v in shape_hw)
    px = int(box_px)
    s = pointwise_seconds(60 * px + 10 * h * w, t) + px * math.log2(max(px, 2)) * t.pointwise_s
    return Seconds(
        "focus estimate",
        FACTORS["focus"] * s,
        {"cone_px": px, "image_px": f"{w}x{h}"},
        "A smaller depth map or a smaller accuracy are faster.",
    )


def images_seconds(count: int, hw: Sequence[int]) -> Seconds:
    """Writing ``count`` PNG images of ``hw = (h, w)`` pixels (:data:`PNG_S_PER_PX`)."""
    n = int(count)
    return Seconds("the PNG files", n * int(hw[0]) * int(hw[1]) * PNG_S_PER_PX, {"images": n})


def sheet_seconds(panels: int, hw: Sequence[int]) -> Seconds:
    """A matplotlib contact sheet of ``panels`` images of ``hw`` pixels
    (:data:`FIGURE_S_PER_PANEL` each, and the sheet's pixels)."""
    n = int(panels)
    return Seconds(
        "the contact sheet",
        n * (FIGURE_S_PER_PANEL + int(hw[0]) * int(hw[1]) * PNG_S_PER_PX),
        {"panels": n},
    )
