"""Pattern alignment for moving panels (paper Sec. 3.6, Eqs. 9-10).

The decomposition computes both attenuation patterns on one common field, pixel for pixel. A
real headset's panels change magnification as they move, sit slightly rotated, shifted and
tilted, and are seen through a lens with distortion and lateral chromatic aberration. This module
warps the patterns so that they land where the decomposition meant them.

Frames (all 2-D, **normalised**, ``grid_sample``'s ``align_corners=False`` convention: ``-1`` and
``+1`` are the outer edges of the outer pixels, pixel ``i`` of ``n`` is centred at
``(2 i + 1) / n - 1``, x to the right, y down):

* ``panel``: the pixels of one panel (front or back) as addressed by the display driver.
* ``reference``: the front panel's own pixel grid in the **reference configuration** (the front
  layer at its reference position ``delta_1,ref``, where ``T_1 = I`` and ``A_1 = I``), *without*
  lens distortion. This is the frame of the decomposed patterns: a pattern of any resolution
  covers ``[-1, 1]^2`` of it, and the decomposition's field of view is the front panel's
  reference field.
* ``seen``: where the eye (or the calibration camera) sees a point, expressed in the reference
  frame, i.e. after the lens distortion. An ideal, undistorted display shows reference point
  ``r`` at seen point ``r``.

The model (Eq. 10 without the camera: ``c = K P seen``) maps a panel point ``p`` of layer ``i`` at
position ``delta`` (dpt), colour channel ``c``, to ::

    seen = D_{i,c}( A_i . T_i(delta) . p )          (seen_from_panel)

with ``T_i(delta)`` (2x3, Eq. 9) the layer at ``delta`` into its own reference configuration,
``A_i`` (2x3) layer ``i``'s reference configuration into the front's (``A_1 = I``), and
``D_{i,c}`` OpenCV's radial-tangential distortion ``(k1, k2, p1, p2, k3)``. The paper's Eq. 10
writes ``D_i`` next to the panel pattern; here it acts after ``A_i T_i``, in the reference frame,
because the magnifier's distortion acts on the virtual image, after the panel's position has set
its magnification. (With one fixed lens ``D`` then does not depend on the layer's position.)

:func:`align_patterns` shows, at every panel pixel ``p``, the pattern's value at
``seen_from_panel(p)``; then the eye sees pattern value ``x`` at reference point ``x`` on both
layers. That is one bilinear resampling per panel and channel (one ``grid_sample`` call with one
grid per channel): the transforms are composed, never applied one after another.
:func:`unalign_patterns` samples the panels at ``panel_from_seen`` (the inverse map; ``D`` is
inverted by fixed-point iteration) and returns the patterns the eye sees.
"""

from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from gazelayer import atomic
from gazelayer.checks import image_tensor, real_number
from gazelayer.inputs import InputKind, finite_tree, read_text
from gazelayer.linop import LinearOperator
from gazelayer.optics import Layer

__all__ = [
    "Layer",
    "LayerCalibration",
    "Calibration",
    "SCHEMA_VERSION",
    "N_CHANNELS",
    "reference_from_panel_affine",
    "reference_from_panel",
    "seen_from_panel",
    "panel_from_seen",
    "distort",
    "undistort",
    "pixel_grid",
    "valid_mask",
    "align_patterns",
    "unalign_patterns",
    "PatternWarp",
]

SCHEMA_VERSION = 1
"""Version of the calibration JSON schema written by :meth:`Calibration.to_json`."""

N_CHANNELS = 3
"""Colour channels with their own distortion ``D_{i,c}`` (R, G, B)."""

_SCHEMA_NAME = "gazelayer.calibration"
_NO_DISTORTION = (0.0, 0.0, 0.0, 0.0, 0.0)


def _floats(name: str, values, n: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(real_number(name, v) for v in values)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}") from None
    if n is not None and len(out) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(out)}")
    if n is None and len(out) == 0:
        raise ValueError(f"{name} must not be empty")
    return out


def _poly(coeffs: tuple[float, ...], x: float) -> float:
    """Polynomial with ascending coefficients ``coeffs`` at ``x`` (Horner)."""
    acc = 0.0
    for c in reversed(coeffs):
        acc = acc * x + c
    return acc


@dataclass(frozen=True)
class LayerCalibration:
    """Calibrated warp of one layer: ``T_i(delta)``, ``A_i`` and ``D_{i,c}`` (Sec. 3.6).

    ``T_i(delta) = [R(rotation_rad) . diag(s_x, s_y) . [[1, shear], [0, 1]] | (t_x, t_y)]`` with
    ``s_x, s_y, t_x, t_y`` polynomials in ``delta - reference_dpt`` (the "polynomial fitting of the
    scaling and translation components" of Sec. 3.7) and a fixed rotation and shear (the panel
    keeps its orientation as it slides). All lengths are in normalised frame units (see module
    docstring).

    Attributes:
        reference_dpt: the layer's reference position ``delta_i,ref`` in dpt (its smallest field).
        scale_poly: ``(s_x coefficients, s_y coefficients)``, ascending powers of
            ``delta - reference_dpt`` (dpt), dimensionless.
        shift_poly: ``(t_x coefficients, t_y coefficients)``, ascending powers, normalised units.
        rotation_rad: fixed rotation of ``T_i`` in rad.
        shear: fixed shear of ``T_i`` (dimensionless).
        alignment: ``A_i`` as a 2x3 matrix (rows), reference of this layer into the front's
            reference frame; the identity for the front layer.
        distortion: ``D_{i,c}``, one ``(k1, k2, p1, p2, k3)`` per colour channel (R, G, B),
            OpenCV's radial-tangential model in reference-frame units.
        range_dpt: ``(lo, hi)`` in dpt where the polynomials were fitted, or ``None`` (no limit);
            positions outside are refused.
    """

    reference_dpt: float = 0.0
    scale_poly: tuple[tuple[float, ...], tuple[float, ...]] = ((1.0,), (1.0,))
    shift_poly: tuple[tuple[float, ...], tuple[float, ...]] = ((0.0,), (0.0,))
    rotation_rad: float = 0.0
    shear: float = 0.0
    alignment: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
    )
    distortion: tuple[tuple[float, ...], ...] = (_NO_DISTORTION,) * N_CHANNELS
    range_dpt: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        ref = real_number("reference_dpt", self.reference_dpt, nonnegative=True)
        object.__setattr__(self, "reference_dpt", ref)
        for name in ("scale_poly", "shift_poly"):
            value = getattr(self, name)
            if len(value) != 2:
                raise ValueError(f"{name} must hold two coefficient lists (x, y), got {value!r}")
            object.__setattr__(self, name, tuple(_floats(f"{name}[{k}]", v) for k, v in enumerate(value)))
        object.__setattr__(self, "rotation_rad", real_number("rotation_rad", self.rotation_rad))
        object.__setattr__(self, "shear", real_number("shear", self.shear))
        if len(self.alignment) != 2:
            raise ValueError(f"alignment must be a 2x3 matrix, got {self.alignment!r}")
        object.__setattr__(
            self,
            "alignment",
            tuple(_floats(f"alignment[{k}]", row, 3) for k, row in enumerate(self.alignment)),
        )
        if len(self.distortion) != N_CHANNELS:
            raise ValueError(
                f"distortion must hold {N_CHANNELS} coefficient sets (R, G, B), got {len(self.distortion)}"
            )
        object.__setattr__(
            self,
            "distortion",
            tuple(_floats(f"distortion[{c}]", d, 5) for c, d in enumerate(self.distortion)),
        )
        if self.range_dpt is not None:
            lo, hi = _floats("range_dpt", self.range_dpt, 2)
            if not (0 <= lo <= hi):
                raise ValueError(f"range_dpt must satisfy 0 <= lo <= hi, got {self.range_dpt!r}")
            object.__setattr__(self, "range_dpt", (lo, hi))

    def T(self, position_dpt: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``T_i(delta)`` of Eq. 9 at ``position_dpt`` (dpt) as a 2x3 matrix (panel at ``delta`` ->
        this layer's reference configuration)."""
        d = self.check_position(position_dpt) - self.reference_dpt
        sx, sy = (_poly(c, d) for c in self.scale_poly)
        tx, ty = (_poly(c, d) for c in self.shift_poly)
        co, si = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        # R . diag(sx, sy) . [[1, h], [0, 1]]
        h = self.shear
        a, b = co * sx, -si * sy
        c_, e = si * sx, co * sy
        return ((a, a * h + b, tx), (c_, c_ * h + e, ty))

    def check_position(self, position_dpt: float, name: str = "position_dpt") -> float:
        """``position_dpt`` as a float after checking it is finite, >= 0 and inside ``range_dpt``."""
        p = real_number(name, position_dpt, nonnegative=True)
        if self.range_dpt is not None:
            lo, hi = self.range_dpt
            tol = 1e-6 * max(1.0, hi - lo)
            if not (lo - tol <= p <= hi + tol):
                raise ValueError(f"{name} = {p} dpt lies outside the calibrated range [{lo}, {hi}] dpt")
        return p

    def _to_dict(self) -> dict:
        return {
            "reference_dpt": self.reference_dpt,
            "scale_poly": [list(c) for c in self.scale_poly],
            "shift_poly": [list(c) for c in self.shift_poly],
            "rotation_rad": self.rotation_rad,
            "shear": self.shear,
            "alignment": [list(r) for r in self.alignment],
            "distortion": [list(d) for d in self.distortion],
            "range_dpt": None if self.range_dpt is None else list(self.range_dpt),
        }

    @classmethod
    def _from_dict(cls, d: dict, where: str) -> LayerCalibration:
        if not isinstance(d, dict):
            raise ValueError(f"{where} must be an object, got {type(d).__name__}")
        keys = (
            "reference_dpt",
            "scale_poly",
            "shift_poly",
            "rotation_rad",
            "shear",
            "alignment",
            "distortion",
            "range_dpt",
        )
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"{where} is missing {', '.join(missing)}")
        try:
            return cls(
                reference_dpt=d["reference_dpt"],
                scale_poly=tuple(tuple(c) for c in d["scale_poly"]),
                shift_poly=tuple(tuple(c) for c in d["shift_poly"]),
                rotation_rad=d["rotation_rad"],
                shear=d["shear"],
                alignment=tuple(tuple(r) for r in d["alignment"]),
                distortion=tuple(tuple(c) for c in d["distortion"]),
                range_dpt=None if d["range_dpt"] is None else tuple(d["range_dpt"]),
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class Calibration:
    """A headset's alignment calibration (Sec. 3.6-3.7): one :class:`LayerCalibration` per layer.

    The front layer's ``alignment`` is the identity by definition (``A_1 = I``). Save with
    :meth:`to_json`, load with :meth:`from_json` (schema version :data:`SCHEMA_VERSION`).
    """

    front: LayerCalibration = field(default_factory=LayerCalibration)
    back: LayerCalibration = field(default_factory=LayerCalibration)

    def __post_init__(self) -> None:
        for name in ("front", "back"):
            if not isinstance(getattr(self, name), LayerCalibration):
                raise ValueError(
                    f"{name} must be a LayerCalibration, got {type(getattr(self, name)).__name__}"
                )
        a = self.front.alignment
        if any(abs(a[i][j] - (1.0 if i == j else 0.0)) > 0 for i in range(2) for j in range(3)):
            raise ValueError(f"front.alignment must be the identity (A_1 = I), got {a!r}")

    @classmethod
    def identity(cls) -> Calibration:
        """The ideal headset: no magnification change, misalignment or distortion."""
        return cls(LayerCalibration(), LayerCalibration())

    def layer(self, layer: Layer) -> LayerCalibration:
        """The calibration of ``layer``."""
        if not isinstance(layer, Layer):
            raise ValueError(f"layer must be a Layer, got {layer!r}")
        return self.front if layer is Layer.FRONT else self.back

    def to_dict(self) -> dict:
        """The JSON-ready dictionary written by :meth:`to_json`."""
        return {
            "schema": _SCHEMA_NAME,
            "version": SCHEMA_VERSION,
            "front": self.front._to_dict(),
            "back": self.back._to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "calibration") -> Calibration:
        """Inverse of :meth:`to_dict`; a clear ``ValueError`` on a wrong schema or version."""
        if not isinstance(d, dict) or d.get("schema") != _SCHEMA_NAME:
            raise ValueError(f'{source} is not a gazelayer calibration (no "schema": "{_SCHEMA_NAME}")')
        if d.get("version") != SCHEMA_VERSION:
            raise ValueError(
                f"{source} has schema version {d.get('version')!r}; this gazelayer reads "
                f"version {SCHEMA_VERSION}"
            )
        for k in ("front", "back"):
            if k not in d:
                raise ValueError(f"{source} is missing the {k!r} layer")
        front = LayerCalibration._from_dict(d["front"], f"{source}: front")
        back = LayerCalibration._from_dict(d["back"], f"{source}: back")
        try:
            return cls(front, back)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    def to_json(self, path) -> None:
        """Write the calibration to ``path`` as JSON (schema version :data:`SCHEMA_VERSION`),
        atomically (:func:`gazelayer.atomic.write_text`)."""
        atomic.write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_json(cls, path) -> Calibration:
        """Read a calibration written by :meth:`to_json`. A truncated or malformed file, or one of
        another schema version, raises ``ValueError`` naming the file."""
        path = pathlib.Path(path)
        text = read_text(path, InputKind.CALIBRATION)  # a regular file, size-capped; FileNotFoundError
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"calibration file {path} is not valid JSON (truncated?): {exc}") from None
        finite_tree(d, f"calibration file {path}")  # NaN, Infinity by key
        return cls.from_dict(d, f"calibration file {path}")


# --------------------------------------------------------------------------------------------
# coordinate maps (pure tensor functions)


def reference_from_panel_affine(warp: LayerCalibration, position_dpt: float) -> tuple[tuple[float, ...], ...]:
    """The composed 2x3 affine ``A_i . T_i(delta)`` (panel at ``position_dpt`` dpt -> reference
    frame), as nested tuples of floats (computed in double precision)."""
    t = warp.T(position_dpt)
    a = warp.alignment
    m = [
        [sum(a[i][k] * t[k][j] for k in range(2)) + (a[i][2] if j == 2 else 0.0) for j in range(3)]
        for i in range(2)
    ]
    return tuple(tuple(r) for r in m)


def _xy(xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The two coordinates of ``xy`` ``(..., 2)`` as contiguous tensors (the element-wise maths
    below then runs on dense memory; the values are the same)."""
    return xy[..., 0].contiguous(), xy[..., 1].contiguous()


def _apply_affine(m, xy: torch.Tensor) -> torch.Tensor:
    x, y = _xy(xy)
    return torch.stack([m[0][0] * x + m[0][1] * y + m[0][2], m[1][0] * x + m[1][1] * y + m[1][2]], dim=-1)


def _invert_affine(m):
    a, b, c = m[0]
    d, e, f = m[1]
    det = a * e - b * d
    if not math.isfinite(det) or abs(det) < 1e-12:
        raise ValueError(f"the affine transform {m!r} is singular")
    ia, ib, id_, ie = e / det, -b / det, -d / det, a / det
    return ((ia, ib, -(ia * c + ib * f)), (id_, ie, -(id_ * c + ie * f)))


def _check_points(xy: torch.Tensor, name: str = "xy") -> None:
    if not isinstance(xy, torch.Tensor) or xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"{name} must be a tensor of shape (..., 2), got {getattr(xy, 'shape', type(xy))}")
    if not xy.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {xy.dtype}")


def distort(xy: torch.Tensor, coeffs) -> torch.Tensor:
    """OpenCV's radial-tangential distortion ``D`` of normalised points ``xy`` ``(..., 2)`` with
    ``coeffs = (k1, k2, p1, p2, k3)`` (dimensionless, in the points' units)."""
    _check_points(xy)
    return torch.stack(_distort_xy(*_xy(xy), _floats("coeffs", coeffs, 5)), dim=-1)


def _distort_xy(
    x: torch.Tensor, y: torch.Tensor, coeffs: tuple[float, ...]
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`distort` on separate coordinate tensors. Terms whose coefficients are zero are left
    out: they add exact zeros (the result is the same, up to the sign of a zero)."""
    k1, k2, p1, p2, k3 = coeffs
    r2 = x * x + y * y
    if k3 != 0:
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    elif k2 != 0:
        radial = 1 + r2 * (k1 + r2 * k2)
    else:
        radial = 1 + r2 * k1
    if p1 == 0 and p2 == 0:
        return x * radial, y * radial
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def undistort(xy: torch.Tensor, coeffs, iterations: int = 20) -> torch.Tensor:
    """Inverse of :func:`distort` by OpenCV's fixed-point iteration (``iterations`` steps, enough
    for the mild distortion of a headset lens: the error shrinks by about ``3 k1 r^2`` a step)."""
    _check_points(xy)
    k1, k2, p1, p2, k3 = _floats("coeffs", coeffs, 5)
    xd, yd = _xy(xy)
    x, y = xd, yd
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    return torch.stack([x, y], dim=-1)


def reference_from_panel(xy: torch.Tensor, warp: LayerCalibration, position_dpt: float) -> torch.Tensor:
    """``A_i . T_i(delta) . xy``: panel points ``(..., 2)`` (normalised panel frame) of a layer at
    ``position_dpt`` (dpt) in the (undistorted) reference frame."""
    _check_points(xy)
    return _apply_affine(reference_from_panel_affine(warp, position_dpt), xy)


def seen_from_panel(
    xy: torch.Tensor, warp: LayerCalibration, position_dpt: float, channel: int
) -> torch.Tensor:
    """Eq. 10 without the camera: where the eye sees panel points ``xy`` ``(..., 2)`` of a layer at
    ``position_dpt`` (dpt) in colour ``channel`` (0 = R, 1 = G, 2 = B), in the reference frame:
    ``D_{i,c}(A_i T_i(delta) xy)``."""
    return distort(reference_from_panel(xy, warp, position_dpt), warp.distortion[_channel(channel)])


def panel_from_seen(
    xy: torch.Tensor, warp: LayerCalibration, position_dpt: float, channel: int, iterations: int = 20
) -> torch.Tensor:
    """Inverse of :func:`seen_from_panel`: the panel points seen at reference-frame points ``xy``."""
    _check_points(xy)
    m = _invert_affine(reference_from_panel_affine(warp, position_dpt))
    return _apply_affine(m, undistort(xy, warp.distortion[_channel(channel)], iterations))


def _channel(channel: int) -> int:
    if not (isinstance(channel, int) and 0 <= channel < N_CHANNELS):
        raise ValueError(f"channel must be an int in [0, {N_CHANNELS}), got {channel!r}")
    return channel


def pixel_grid(height: int, width: int, *, device=None, dtype=torch.float32) -> torch.Tensor:
    """Normalised pixel centres of an ``height x width`` image, shape ``(height, width, 2)`` as
    ``(x, y)`` — the identity sampling grid of ``grid_sample(align_corners=False)``."""
    if not (isinstance(height, int) and isinstance(width, int) and height > 0 and width > 0):
        raise ValueError(f"height and width must be positive ints, got {height!r}, {width!r}")
    ys = (torch.arange(height, device=device, dtype=torch.float64) * 2 + 1) / height - 1
    xs = (torch.arange(width, device=device, dtype=torch.float64) * 2 + 1) / width - 1
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx, gy], dim=-1).to(dtype)


# --------------------------------------------------------------------------------------------
# pattern warps


def _check_pattern(name: str, p: torch.Tensor) -> tuple[torch.Tensor, bool]:
    image_tensor(name, p, ndim=(3, 4))
    if p.shape[-3] not in (1, N_CHANNELS):
        raise ValueError(f"{name} must have 1 or {N_CHANNELS} channels, got {p.shape[-3]}")
    batched = p.ndim == 4
    return (p if batched else p.unsqueeze(0)), batched


@dataclass(frozen=True, eq=False)
class PatternWarp(LinearOperator):
    """One layer's pattern warp as a :class:`gazelayer.linop.LinearOperator`: a pattern
    ``in_shape = (C, H, W)`` (``C`` 1 or 3) -> the image ``out_shape = (3, h, w)`` whose channel
    ``c`` samples the pattern bilinearly at ``grids[c]`` (normalised coordinates,
    ``align_corners=False``), zero outside the pattern's field; a 1-channel pattern feeds all three
    colours. Its adjoint scatters back with the same bilinear weights (``grid_sample``'s backward
    pass). :func:`align_patterns` applies it (with the fill value as an offset) per layer."""

    grids: torch.Tensor  # (3, h, w, 2)
    channels: int
    pattern_hw: tuple[int, int]

    def __post_init__(self) -> None:
        if not (
            isinstance(self.grids, torch.Tensor)
            and self.grids.ndim == 4
            and self.grids.shape[0] == N_CHANNELS
        ):
            raise ValueError(f"grids must be a ({N_CHANNELS}, h, w, 2) tensor")
        if self.channels not in (1, N_CHANNELS):
            raise ValueError(f"channels must be 1 or {N_CHANNELS}, got {self.channels!r}")

    @staticmethod
    def of(
        warp: LayerCalibration,
        position_dpt: float,
        pattern_hw: tuple[int, int],
        channels: int = N_CHANNELS,
        *,
        inverse: bool = False,
        device=None,
    ) -> PatternWarp:
        """The warp of a layer calibrated by ``warp`` at ``position_dpt`` (dpt) for patterns of
        ``pattern_hw`` pixels and ``channels`` colours: onto the panel (what
        :func:`align_patterns` does) or, with ``inverse``, back to the reference frame (what
        :func:`unalign_patterns` does); the output has the input's size."""
        if not isinstance(warp, LayerCalibration):
            raise ValueError(f"warp must be a LayerCalibration, got {type(warp).__name__}")
        warp.check_position(position_dpt)
        h, w = (int(v) for v in pattern_hw)
        return PatternWarp(_grids(warp, position_dpt, h, w, inverse, device), channels, (h, w))

    @property
    def in_shape(self) -> tuple[int, ...]:
        return (self.channels, *self.pattern_hw)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return (N_CHANNELS, *self.grids.shape[1:3])

    def _grid(self, b: int, like: torch.Tensor) -> torch.Tensor:
        return (
            self.grids.unsqueeze(0)
            .expand(b, *self.grids.shape)
            .reshape(b * N_CHANNELS, *self.grids.shape[1:])
            .to(like)
        )

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        src = (x.expand(b, N_CHANNELS, h, w) if c == 1 else x).reshape(b * N_CHANNELS, 1, h, w)
        out = F.grid_sample(
            src, self._grid(b, src), mode="bilinear", padding_mode="zeros", align_corners=False
        )
        return out.reshape(b, *self.out_shape)

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        b = y.shape[0]
        grad_out = y.reshape(b * N_CHANNELS, 1, *y.shape[-2:])
        shape_in = torch.empty((b * N_CHANNELS, 1, *self.pattern_hw), device=y.device, dtype=y.dtype)
        grad_in, _ = torch.ops.aten.grid_sampler_2d_backward(
            grad_out,
            shape_in,
            self._grid(b, y),
            0,
            0,
            False,
            [True, False],  # bilinear, zeros
        )
        out = grad_in.reshape(b, N_CHANNELS, *self.pattern_hw)
        return out.sum(1, keepdim=True) if self.channels == 1 else out


def _resample(image: torch.Tensor, grids: torch.Tensor, fill: float) -> torch.Tensor:
    """Sample ``image`` ``(B, C, H, W)`` (C = 1 or 3) with one grid per output channel ``grids``
    ``(3, h, w, 2)``: the :class:`PatternWarp` of those grids, applied to ``image - fill`` and
    offset by ``fill`` again (so that outside the image the result is ``fill``)."""
    warp = PatternWarp(grids, image.shape[1], tuple(image.shape[-2:]))
    if fill == 0.0:
        return warp.forward(image)
    return warp.forward(image - fill) + fill


def _grids(
    warp: LayerCalibration, position_dpt: float, height: int, width: int, inverse: bool, device
) -> torch.Tensor:
    """Sampling grids, one per channel, ``(3, height, width, 2)``: ``seen_from_panel`` of the
    panel's pixel centres (``inverse=False``) or ``panel_from_seen`` of the pattern's."""
    pts = pixel_grid(height, width, device=device)
    if inverse:
        return torch.stack([panel_from_seen(pts, warp, position_dpt, c) for c in range(N_CHANNELS)])
    # seen_from_panel per channel, with the affine part (the same for every channel) computed once,
    # each distinct distortion once, and the results written straight into the grids
    x, y = _xy(reference_from_panel(pts, warp, position_dpt))
    out = torch.empty((N_CHANNELS, height, width, 2), device=device, dtype=pts.dtype)
    done: dict[tuple[float, ...], int] = {}
    for c, coeffs in enumerate(warp.distortion):
        if coeffs in done:
            out[c] = out[done[coeffs]]
            continue
        xd, yd = (x, y) if coeffs == _NO_DISTORTION else _distort_xy(x, y, coeffs)
        out[c, ..., 0], out[c, ..., 1] = xd, yd
        done[coeffs] = c
    return out


def _warp_pair(front, back, front_dpt, back_dpt, calib, fill, inverse):
    if not isinstance(calib, Calibration):
        raise ValueError(f"calib must be a Calibration, got {type(calib).__name__}")
    fill = real_number("fill", fill)
    f4, fb = _check_pattern("front", front)
    b4, bb = _check_pattern("back", back)
    if fb != bb or (fb and f4.shape[0] != b4.shape[0]):
        raise ValueError(
            f"front and back must have the same batch layout, got {tuple(front.shape)} and {tuple(back.shape)}"
        )
    calib.front.check_position(front_dpt, "front_dpt")
    calib.back.check_position(back_dpt, "back_dpt")
    out = []
    for p, warp, pos in ((f4, calib.front, front_dpt), (b4, calib.back, back_dpt)):
        if _is_identity(warp, pos):
            # the composed map is exactly the identity: sampling at the pixel centres would only
            # add float32 rounding of the grid, so return the pattern itself (exact).
            r = p.expand(p.shape[0], N_CHANNELS, *p.shape[-2:]).clone()
        else:
            grids = _grids(warp, pos, p.shape[-2], p.shape[-1], inverse, p.device)
            r = _resample(p, grids, fill)
        out.append(r if fb else r[0])
    return out[0], out[1]


def _is_identity(warp: LayerCalibration, position_dpt: float) -> bool:
    m = reference_from_panel_affine(warp, position_dpt)
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    return m == eye and all(d == _NO_DISTORTION for d in warp.distortion)


def align_patterns(
    front: torch.Tensor,
    back: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    calib: Calibration,
    fill: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp decomposed patterns into panel images for the layers' current positions (Sec. 3.6).

    Args:
        front, back: patterns in the reference frame, ``(C, H, W)`` or ``(B, C, H, W)``, ``C`` 1 or
            3 (a 1-channel pattern is shown in all three colours), float, any device; both cover
            the reference field ``[-1, 1]^2``, each at its own resolution.
        front_dpt, back_dpt: the layers' current positions ``delta_1``, ``delta_2`` in dpt.
        calib: the headset's :class:`Calibration`.
        fill: value shown where a panel pixel lies outside the pattern's field (intensity).

    Returns:
        ``(front_panel, back_panel)``, 3-channel images of the patterns' sizes, on their device:
        panel pixel ``p`` of layer ``i`` and channel ``c`` shows the pattern at
        ``D_{i,c}(A_i T_i(delta_i) p)``, one bilinear resampling per panel and channel.
        :func:`Calibration.identity` leaves the patterns unchanged (to float rounding).
    """
    return _warp_pair(front, back, front_dpt, back_dpt, calib, fill, inverse=False)


def unalign_patterns(
    front_panel: torch.Tensor,
    back_panel: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    calib: Calibration,
    fill: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`align_patterns`: the patterns in the reference frame that the eye sees
    when the panels show ``front_panel`` and ``back_panel`` at ``front_dpt``, ``back_dpt`` (dpt).

    ``unalign_patterns(*align_patterns(f, b, ...), ...)`` returns ``f, b`` up to two bilinear
    interpolations inside :func:`valid_mask`; outside it the panels do not cover the field and the
    result is ``fill``.
    """
    return _warp_pair(front_panel, back_panel, front_dpt, back_dpt, calib, fill, inverse=True)


def valid_mask(
    calib: Calibration,
    front_dpt: float,
    back_dpt: float,
    height: int,
    width: int,
    margin_px: float = 2.0,
    *,
    device=None,
) -> torch.Tensor:
    """Pixels of a ``height x width`` pattern (reference frame) that both panels show in every
    colour: ``(height, width)`` bool. A pixel is valid when it lies at least ``margin_px`` pixels
    inside the pattern's edge and the panel points that show it lie at least ``margin_px`` (in
    pattern pixels) inside each panel's edge; there the round trip
    :func:`unalign_patterns` after :func:`align_patterns` does not touch the padding."""
    if not isinstance(calib, Calibration):
        raise ValueError(f"calib must be a Calibration, got {type(calib).__name__}")
    margin = real_number("margin_px", margin_px)
    pts = pixel_grid(height, width, device=device, dtype=torch.float64)
    lim_x, lim_y = 1 - 2 * margin / width, 1 - 2 * margin / height
    ok = (pts[..., 0].abs() <= lim_x) & (pts[..., 1].abs() <= lim_y)
    for warp, pos, name in ((calib.front, front_dpt, "front_dpt"), (calib.back, back_dpt, "back_dpt")):
        warp.check_position(pos, name)
        for c in range(N_CHANNELS):
            p = panel_from_seen(pts, warp, pos, c)
            ok &= (p[..., 0].abs() <= lim_x) & (p[..., 1].abs() <= lim_y)
    return ok
