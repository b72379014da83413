"""The cost of a computation, known before it is made (issue 18), and the limits on it.

Blur sizes, pupil views and depth layers follow from diopter differences (DESIGN, "The optics":
a point at ``D`` seen by an eye focused at ``D_f`` blurs into a disc of ``pupil |D - D_f| /
pitch`` pixels). Nothing in the numerics bounds those differences, so a depth map read in the
wrong unit (2000 dpt), a focus of 1e9 dpt or two layers far apart would allocate until the
machine gives up. This module computes, from the inputs alone (sizes, diopter ranges, pupil,
slices), what a call will allocate:

* :func:`focal_stack_cost` -- :func:`gazelayer.render.focal_stack` / ``dof_image``;
* :func:`stack_model_cost` -- :mod:`gazelayer.layers`' forward model (``perceive``, the stack
  model behind NTF) and :func:`ntf_cost` for :func:`gazelayer.decompose.ntf`;

each a :class:`Cost` (peak bytes, and the counts that drive them: depth layers, pupil views,
blur and FFT sizes). The sizes come from the functions the renderer and the forward model use
to size their own work (:mod:`gazelayer.optics`' margins and FFT lengths, the depth bins and view
counts below), so the estimate cannot drift from the work; ``tests/test_cost.py`` holds each
estimate against the memory the call really takes.

:func:`check` refuses a cost above a limit with :class:`gazelayer.errors.CostError` (an
``InputError``, so a ``ValueError``, naming what is too large and how to lower or raise it). The limit is the caller's ``max_bytes``, else
:func:`default_max_bytes`: ``$GAZELAYER_MAX_MEMORY`` (what ``gazelayer --max-memory`` sets, so
that it reaches the worker processes of a sweep too) or :data:`DEFAULT_MAX_BYTES`, sized for the
24 GB machine this project runs on, shared by several users.

Caps that follow the physics, for the boundaries (the command line, the web viewer): the eye
accommodates over :data:`ACCOMMODATION_DPT`, its pupil spans :data:`PUPIL_M`, nothing nearer
than :data:`MAX_SCENE_DPT` can be seen at all, and no pixel is finer than :data:`MIN_PITCH_RAD`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

from gazelayer.errors import CostError

__all__ = [
    "Cost",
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
        """The counts in words, e.g. ``28572 depth layers, blur up to 14286 px``."""
        parts = []
        for key, value in self.counts.items():
            v = f"{value:.4g}" if isinstance(value, float) else f"{value}"
            parts.append(f"{key.replace('_', ' ')} {v}")
        return ", ".join(parts)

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
    text = os.environ.get(MAX_MEMORY_ENV)
    if text is None or not text.strip():
        return DEFAULT_MAX_BYTES
    try:
        return parse_bytes(text)
    except ValueError as exc:
        raise ValueError(f"${MAX_MEMORY_ENV}: {exc}") from None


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
