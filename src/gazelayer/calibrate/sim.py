"""A simulated headset-and-camera rig: the stand-in for a real headset in calibration (Sec. 3.7).

Ground truth, per panel (front, back): pixel count, physical width, travel range (dpt), in-plane
rotation, tilt, lateral offset and lateral drift of the rail; shared: the magnifier (focal length,
eye relief, per-channel radial-tangential distortion with lateral chromatic aberration); a pinhole
camera with intrinsics ``K`` at the eye position, slightly rotated.

The imaging chain of a panel point ``p`` (normalised panel frame, see :mod:`gazelayer.align`) of a
panel at position ``delta`` (dpt), colour channel ``c``:

1. on the panel: ``q = R(roll) . p * width / 2 + offset(delta)`` metres from the lens axis, at an
   axial distance ``s' = s(delta) + tan(tilt) . q`` behind the magnifier, with
   ``s(delta) = optics.panel_m_from_image_dpt(delta, f)`` and ``offset(delta) = offset +
   drift * (s(delta) - s(reference))``;
2. through the thin magnifier, seen from an eye ``e`` metres in front of it: tan-angle
   ``a = q f / (s' (f - e) + e f)`` (the magnification law of
   :func:`gazelayer.optics.virtual_image_fov_rad`: the field's half-angle is
   ``atan(width / 2 * f / (s (f - e) + e f))``);
3. lens distortion in tan-angle units, OpenCV's model, per channel: ``a_d = D_c(a)``;
4. camera: ``pixel = K . pi(R_cam . (a_d, 1))``.

:meth:`Rig.project` evaluates it for points; :meth:`Rig.render` inverts it for every camera pixel
(supersampled) and samples the displayed panel image, adding camera noise. A rig is the camera
callable of :func:`gazelayer.calibrate.calibrate`.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field, replace

import numpy as np
import torch
import torch.nn.functional as F

from gazelayer.align import N_CHANNELS, Layer, distort, undistort
from gazelayer.checks import real_number
from gazelayer.optics import panel_m_from_image_dpt, prototype, virtual_image_fov_rad

__all__ = ["PanelTruth", "LensTruth", "CameraTruth", "Rig"]

_NODE_PX = 4


def _distort_np(xy: np.ndarray, k) -> np.ndarray:
    return distort(torch.from_numpy(np.ascontiguousarray(xy, dtype=np.float64)), k).numpy()


def _rotation(rvec) -> np.ndarray:
    """Rodrigues rotation matrix of a rotation vector (rad)."""
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


@dataclass(frozen=True)
class PanelTruth:
    """One simulated panel.

    Attributes:
        n_px: pixels across (square panel).
        width_m: physical width of the active area in metres.
        range_dpt: ``(lo, hi)`` travel range of its virtual image in dpt.
        rotation_deg: in-plane rotation about the optical axis, degrees.
        tilt_deg: ``(about y, about x)``: tilt of the panel plane, degrees (changes the axial
            distance by ``tan(tilt) * x`` and ``tan(tilt) * y``).
        offset_m: lateral offset ``(x, y)`` of the panel centre from the lens axis at the
            reference position, metres.
        drift: lateral shift ``(x, y)`` per metre of axial travel (a rail not parallel to the axis).
    """

    n_px: int
    width_m: float
    range_dpt: tuple[float, float]
    rotation_deg: float = 0.0
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    offset_m: tuple[float, float] = (0.0, 0.0)
    drift: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not (isinstance(self.n_px, int) and self.n_px > 1):
            raise ValueError(f"n_px must be an int > 1, got {self.n_px!r}")
        real_number("width_m", self.width_m, positive=True)
        lo, hi = self.range_dpt
        if not (0 <= lo < hi and math.isfinite(hi)):
            raise ValueError(f"range_dpt must satisfy 0 <= lo < hi, got {self.range_dpt!r}")


@dataclass(frozen=True)
class LensTruth:
    """The magnifier.

    Attributes:
        magnifier_f_m: focal length in metres.
        eye_relief_m: distance from the lens to the eye (camera centre) in metres.
        distortion: ``(k1, k2, p1, p2, k3)`` per colour channel (R, G, B), OpenCV's model in
            tan-angle units (the camera's normalised coordinates); the differences between the
            channels are the lateral chromatic aberration.
    """

    magnifier_f_m: float = 0.07
    eye_relief_m: float = 0.0749
    distortion: tuple[tuple[float, ...], ...] = ((0.0,) * 5,) * N_CHANNELS

    def __post_init__(self) -> None:
        if len(self.distortion) != N_CHANNELS or any(len(d) != 5 for d in self.distortion):
            raise ValueError("distortion must hold 3 sets of (k1, k2, p1, p2, k3)")

    def tan_per_m(self, s_m):
        """Tan-angle per metre of lateral panel position for a panel ``s_m`` metres behind the
        lens: ``f / (s (f - e) + e f)``."""
        f, e = self.magnifier_f_m, self.eye_relief_m
        return f / (s_m * (f - e) + e * f)


@dataclass(frozen=True)
class CameraTruth:
    """A pinhole camera at the eye position.

    Attributes:
        width_px, height_px: image size in pixels.
        fx, fy, cx, cy: intrinsics ``K`` in pixels.
        rotation_rad: small rotation vector of the camera relative to the lens axis, rad.
        noise: standard deviation of additive Gaussian noise, in grey levels (of 255).
        supersample: samples per pixel side when rendering (anti-aliasing).
    """

    width_px: int = 640
    height_px: int = 480
    fx: float = 520.0
    fy: float = 520.0
    cx: float = 319.5
    cy: float = 239.5
    rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: float = 1.0
    supersample: int = 3

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsics matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Rig:
    """A simulated headset with a camera at the eye; ``rig(layer, position_dpt, pattern)`` returns
    the camera image (``(H, W, 3)`` uint8, RGB) of ``pattern`` shown on ``layer`` at
    ``position_dpt``. Deterministic: the noise is seeded by ``seed``, the layer and the position."""

    front: PanelTruth
    back: PanelTruth
    lens: LensTruth = field(default_factory=LensTruth)
    camera: CameraTruth = field(default_factory=CameraTruth)
    seed: int = 0

    # ---------------------------------------------------------------- construction

    @classmethod
    def ideal(cls, n_front_px: int = 720, n_back_px: int = 1440, seed: int = 0) -> Rig:
        """A rig without imperfections: both panels fill the prototype's field at their
        reference positions, no rotation, tilt, offset or distortion."""
        lens = LensTruth()
        rig = cls(
            PanelTruth(n_front_px, 1.0, (1.0, 5.0)),
            PanelTruth(n_back_px, 1.0, (0.0, 4.0)),
            lens,
            CameraTruth(),
            seed,
        )
        return replace(
            rig,
            front=replace(rig.front, width_m=_width(rig, Layer.FRONT, 1.0)),
            back=replace(rig.back, width_m=_width(rig, Layer.BACK, 1.01)),
        )

    @classmethod
    def realistic(cls, seed: int = 0, n_front_px: int = 720, n_back_px: int = 1440) -> Rig:
        """Random imperfections within a hand-assembled headset's bounds, drawn from ``seed``: in-plane rotations
        up to 2 deg, tilts up to 0.2 deg, offsets up to 0.5 mm, rail drift up to 1 %, green
        ``k1`` in [-0.2, 0.2] with a small ``k2`` and tangential terms, a lateral chromatic shift
        of 1 camera pixel (red outwards, blue inwards) at the field's horizontal edge, and a camera
        rotated by up to 1 deg. The magnifier's eye relief gives about 1.5 % magnification change
        across a 4 dpt range."""
        base = cls.ideal(n_front_px, n_back_px, seed)
        g = np.random.default_rng(seed)

        def panel(p: PanelTruth) -> PanelTruth:
            return replace(
                p,
                rotation_deg=float(g.uniform(-2, 2)),
                tilt_deg=tuple(float(v) for v in g.uniform(-0.2, 0.2, 2)),
                offset_m=tuple(float(v) for v in g.uniform(-5e-4, 5e-4, 2)),
                drift=tuple(float(v) for v in g.uniform(-0.01, 0.01, 2)),
            )

        front, back = panel(base.front), panel(base.back)
        k1 = float(g.uniform(-0.2, 0.2))
        k2 = float(g.uniform(-0.05, 0.05))
        p1, p2 = (float(v) for v in g.uniform(-1e-3, 1e-3, 2))
        cam = replace(
            base.camera, rotation_rad=tuple(float(v) for v in g.uniform(-1, 1, 3) * math.radians(1.0))
        )
        edge = math.tan(prototype().fov_rad / 2)  # tan-angle of the field's horizontal edge
        dk1 = 1.0 / (cam.fx * edge**3)  # 1 camera pixel of radial shift at the edge
        dist = tuple((k1 + s * dk1, k2, p1, p2, 0.0) for s in (1.0, 0.0, -1.0))
        return cls(front, back, replace(base.lens, distortion=dist), cam, seed)

    @classmethod
    def worst_case(cls, seed: int = 0, k1: float = 0.2, n_front_px: int = 720, n_back_px: int = 1440) -> Rig:
        """:meth:`realistic` with its bounds at their extremes: in-plane rotations of +2 and
        -2 deg (front, back), tilts and offsets at their bounds, 2 % magnification change across
        the back layer's range (the larger one), green ``k1 = k1`` and a 1-pixel lateral
        chromatic shift at the field's horizontal edge."""
        base = cls.realistic(seed, n_front_px, n_back_px)
        f = base.lens.magnifier_f_m
        lo, hi = base.back.range_dpt
        s_near, s_far = panel_m_from_image_dpt(hi, f), panel_m_from_image_dpt(lo, f)
        change = 0.02
        # eye relief e = f + x with (s_near (f - e) + e f) / (s_far (f - e) + e f) = 1 + change
        x = change * f * f / ((s_far - s_near) - change * (f - s_far))
        edge = math.tan(prototype().fov_rad / 2)
        dk1 = 1.0 / (base.camera.fx * edge**3)
        _, k2, p1, p2, k3 = base.lens.distortion[1]
        dist = tuple((k1 + s * dk1, k2, p1, p2, k3) for s in (1.0, 0.0, -1.0))
        lens = replace(base.lens, eye_relief_m=f + x, distortion=dist)

        def extreme(p: PanelTruth, rot: float) -> PanelTruth:
            return replace(
                p,
                rotation_deg=rot,
                tilt_deg=tuple(0.2 * math.copysign(1, v) for v in p.tilt_deg),
                offset_m=tuple(5e-4 * math.copysign(1, v) for v in p.offset_m),
                drift=tuple(0.01 * math.copysign(1, v) for v in p.drift),
            )

        # the widths keep each field at the prototype's (the eye relief changed the magnifier)
        ideal = replace(cls.ideal(n_front_px, n_back_px, seed), lens=lens)
        front = replace(extreme(base.front, 2.0), width_m=_width(ideal, Layer.FRONT, 1.0))
        back = replace(extreme(base.back, -2.0), width_m=_width(ideal, Layer.BACK, 1.01))
        return cls(front, back, lens, base.camera, seed)

    # ---------------------------------------------------------------- geometry

    def panel(self, layer: Layer) -> PanelTruth:
        """The truth of ``layer``."""
        if not isinstance(layer, Layer):
            raise ValueError(f"layer must be a Layer, got {layer!r}")
        return self.front if layer is Layer.FRONT else self.back

    def reference_dpt(self, layer: Layer) -> float:
        """The end of ``layer``'s range where its field is smallest (Sec. 3.6's reference)."""
        return _reference_dpt(self.panel(layer).range_dpt, self.lens)

    def field_rad(self, layer: Layer, position_dpt: float) -> float:
        """Angular width (rad) of ``layer``'s virtual image at ``position_dpt`` (untilted, centred),
        from :func:`gazelayer.optics.virtual_image_fov_rad`."""
        p = self.panel(layer)
        return virtual_image_fov_rad(p.width_m, position_dpt, self.lens.magnifier_f_m, self.lens.eye_relief_m)

    def _check_position(self, layer: Layer, position_dpt: float) -> float:
        lo, hi = self.panel(layer).range_dpt
        p = float(position_dpt)
        if not (math.isfinite(p) and lo - 1e-9 <= p <= hi + 1e-9):
            raise ValueError(
                f"position_dpt = {position_dpt} lies outside the {layer.value} panel's range [{lo}, {hi}] dpt"
            )
        return p

    def _panel_geometry(self, layer: Layer, position_dpt: float):
        p = self.panel(layer)
        f = self.lens.magnifier_f_m
        s = panel_m_from_image_dpt(self._check_position(layer, position_dpt), f)
        s_ref = panel_m_from_image_dpt(self.reference_dpt(layer), f)
        offset = np.asarray(p.offset_m) + np.asarray(p.drift) * (s - s_ref)
        th = math.radians(p.rotation_deg)
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        grad = np.tan(np.radians(np.asarray(p.tilt_deg, dtype=np.float64)))
        return p, s, offset, rot, grad

    def tan_angle(self, layer: Layer, position_dpt: float, panel_xy) -> np.ndarray:
        """Undistorted tan-angles ``(N, 2)`` at which the eye sees panel points ``panel_xy``
        ``(N, 2)`` (normalised panel frame) of ``layer`` at ``position_dpt`` (dpt)."""
        p, s, offset, rot, grad = self._panel_geometry(layer, position_dpt)
        xy = np.asarray(panel_xy, dtype=np.float64).reshape(-1, 2)
        q = xy @ rot.T * (p.width_m / 2) + offset
        s_pt = s + q @ grad
        f, e = self.lens.magnifier_f_m, self.lens.eye_relief_m
        return q * (f / (s_pt * (f - e) + e * f))[:, None]

    def project(self, layer: Layer, position_dpt: float, panel_xy, channel: int) -> np.ndarray:
        """Camera pixels ``(N, 2)`` (x, y; pixel centres at integers) where channel ``channel``
        of panel points ``panel_xy`` ``(N, 2)`` of ``layer`` at ``position_dpt`` lands."""
        a = _distort_np(self.tan_angle(layer, position_dpt, panel_xy), self.lens.distortion[channel])
        d = np.concatenate([a, np.ones((a.shape[0], 1))], axis=1) @ _rotation(self.camera.rotation_rad).T
        uvw = d @ self.camera.K.T
        return uvw[:, :2] / uvw[:, 2:]

    # ---------------------------------------------------------------- rendering

    def _panel_from_pixels(
        self, layer: Layer, position_dpt: float, uv: torch.Tensor, channel: int
    ) -> torch.Tensor:
        """Panel points (normalised) seen at camera pixels ``uv`` ``(..., 2)`` (float64)."""
        p, s, offset, rot, grad = self._panel_geometry(layer, position_dpt)
        kinv = torch.as_tensor(np.linalg.inv(self.camera.K), dtype=torch.float64)
        r_t = torch.as_tensor(_rotation(self.camera.rotation_rad).T, dtype=torch.float64)
        ray = torch.cat([uv, torch.ones_like(uv[..., :1])], dim=-1) @ kinv.T @ r_t.T  # camera -> headset
        ax, ay = undistort(ray[..., :2] / ray[..., 2:], self.lens.distortion[channel], iterations=30).unbind(
            -1
        )
        # solve a = q f / ((s + g.q)(f - e) + e f) for q: (f I - (f - e) a g^T) q = a (s (f - e) + e f)
        f, e = self.lens.magnifier_f_m, self.lens.eye_relief_m
        c0 = s * (f - e) + e * f
        gx, gy = float(grad[0]), float(grad[1])
        m00, m01 = f - (f - e) * ax * gx, -(f - e) * ax * gy
        m10, m11 = -(f - e) * ay * gx, f - (f - e) * ay * gy
        bx, by = ax * c0, ay * c0
        det = m00 * m11 - m01 * m10
        qx, qy = (m11 * bx - m01 * by) / det, (m00 * by - m10 * bx) / det
        qx, qy = qx - offset[0], qy - offset[1]
        # p = R^T q / (width / 2)
        px = (rot[0, 0] * qx + rot[1, 0] * qy) / (p.width_m / 2)
        py = (rot[0, 1] * qx + rot[1, 1] * qy) / (p.width_m / 2)
        return torch.stack([px, py], dim=-1)

    def render(self, layer: Layer, position_dpt: float, pattern) -> np.ndarray:
        """The camera image ``(H, W, 3)`` uint8 (RGB) of ``pattern`` — a panel image
        ``(n_px, n_px)`` or ``(n_px, n_px, 3)`` of intensities in [0, 1] — shown on ``layer`` at
        ``position_dpt`` (dpt). Outside the panel the camera sees black."""
        pnl = self.panel(layer)
        img = np.asarray(pattern, dtype=np.float32)
        if img.ndim == 2:
            img = np.repeat(img[..., None], N_CHANNELS, axis=2)
        if img.shape != (pnl.n_px, pnl.n_px, N_CHANNELS):
            raise ValueError(
                f"pattern must have shape ({pnl.n_px}, {pnl.n_px}) or ({pnl.n_px}, {pnl.n_px}, 3) "
                f"for the {layer.value} panel, got {np.shape(pattern)}"
            )
        if not np.isfinite(img).all():
            raise ValueError("pattern contains NaN or inf")
        cam = self.camera
        n = cam.supersample
        # the exact inverse map on nodes every _NODE_PX camera pixels, spanning the image from
        # edge to edge, interpolated bilinearly to the supersamples (error below 0.005 px for the
        # mild distortion of a headset lens; the map is smooth)
        hn, wn = -(-cam.height_px // _NODE_PX), -(-cam.width_px // _NODE_PX)
        ny = torch.linspace(-0.5, cam.height_px - 0.5, hn + 1, dtype=torch.float64)
        nx = torch.linspace(-0.5, cam.width_px - 0.5, wn + 1, dtype=torch.float64)
        ngy, ngx = torch.meshgrid(ny, nx, indexing="ij")
        nodes = torch.stack([ngx, ngy], dim=-1)
        sub_y = ((torch.arange(cam.height_px * n, dtype=torch.float64) + 0.5) / (cam.height_px * n)) * 2 - 1
        sub_x = ((torch.arange(cam.width_px * n, dtype=torch.float64) + 0.5) / (cam.width_px * n)) * 2 - 1
        sgy, sgx = torch.meshgrid(sub_y, sub_x, indexing="ij")
        at = torch.stack([sgx, sgy], dim=-1)[None].to(torch.float32)  # supersamples in node-grid coords
        src = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))
        out = []
        for c in range(N_CHANNELS):
            node_map = self._panel_from_pixels(layer, position_dpt, nodes, c).permute(2, 0, 1)[None]
            grid = F.grid_sample(node_map.to(torch.float32), at, mode="bilinear", align_corners=True)
            grid = grid[0].permute(1, 2, 0)
            v = F.grid_sample(
                src[c][None, None], grid[None], mode="bilinear", padding_mode="zeros", align_corners=False
            )
            out.append(F.avg_pool2d(v, n)[0, 0])
        lum = torch.stack(out, dim=-1).numpy().astype(np.float64)
        key = zlib.crc32(f"{self.seed}:{layer.value}:{float(position_dpt):.9f}".encode())
        noise = np.random.default_rng(key).normal(0.0, cam.noise, lum.shape)
        return np.clip(np.rint(12.0 + 220.0 * lum + noise), 0, 255).astype(np.uint8)

    def __call__(self, layer: Layer, position_dpt: float, pattern) -> np.ndarray:
        return self.render(layer, position_dpt, pattern)

    # ---------------------------------------------------------------- reporting

    def summary(self) -> dict:
        """The ground truth as plain numbers (for printing beside a recovered calibration)."""
        out = {}
        for layer in Layer:
            p = self.panel(layer)
            ref = self.reference_dpt(layer)
            other = p.range_dpt[0] if ref == p.range_dpt[1] else p.range_dpt[1]
            mag = math.tan(self.field_rad(layer, other) / 2) / math.tan(self.field_rad(layer, ref) / 2)
            out[layer.value] = {
                "reference_dpt": ref,
                "range_dpt": list(p.range_dpt),
                "magnification_change_pct": 100.0 * (mag - 1.0),
                "rotation_deg": p.rotation_deg,
                "tilt_deg": list(p.tilt_deg),
                "offset_mm": [1e3 * v for v in p.offset_m],
                "drift": list(p.drift),
            }
        out["back_to_front_rotation_deg"] = self.back.rotation_deg - self.front.rotation_deg
        out["back_to_front_scale"] = math.tan(
            self.field_rad(Layer.BACK, self.reference_dpt(Layer.BACK)) / 2
        ) / math.tan(self.field_rad(Layer.FRONT, self.reference_dpt(Layer.FRONT)) / 2)
        out["k1_tan"] = [d[0] for d in self.lens.distortion]
        out["camera_rotation_deg"] = [math.degrees(v) for v in self.camera.rotation_rad]
        return out


def _reference_dpt(range_dpt, lens: LensTruth) -> float:
    """The end of ``range_dpt`` with the smaller field (the larger ``tan_per_m`` loses)."""
    f = lens.magnifier_f_m
    lo, hi = range_dpt
    k_lo = lens.tan_per_m(panel_m_from_image_dpt(lo, f))
    k_hi = lens.tan_per_m(panel_m_from_image_dpt(hi, f))
    return lo if k_lo < k_hi else hi


def _width(rig: Rig, layer: Layer, grow: float) -> float:
    """Panel width (m) whose field at its reference position is the prototype's times ``grow``."""
    lens = rig.lens
    ref = rig.reference_dpt(layer)
    return (
        2
        * math.tan(prototype().fov_rad * grow / 2)
        / lens.tan_per_m(panel_m_from_image_dpt(ref, lens.magnifier_f_m))
    )
