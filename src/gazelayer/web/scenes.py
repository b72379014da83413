"""The scenes a viewer offers: built-in, from files named on the command line, and uploads.

Uploaded files are written only into the store's own folder, under names the store chooses
(never the client's file name), and read back with :func:`gazelayer.scene.read_rgbd`. Without
an upload folder (``upload_dir=None``) that is a temporary folder: the files are deleted as soon
as they are read and the folder goes when the store is closed, so uploads last as long as the
process. With one, each accepted pair stays there (its two files and a ``meta.json`` with its
name, field and depth unit, in a folder of its own) and is offered again by the next store on
that folder; the folder is bounded by ``max_uploads`` pairs and ``max_stored_bytes`` bytes, the
oldest pair deleted first. Messages about an upload speak of "your colour image" and "your
depth map", never of the store's files.

An upload is bounded before any simulation: at most :data:`MAX_UPLOAD_SIDE_PX` a side (read from
the header), a field of at most :data:`MAX_FIELD_DEG`, a pitch no finer than the prototype's
back panel (the display cannot show finer pixels, and blur kernels grow as the pitch shrinks),
and depths of at most :data:`MAX_DEPTH_DPT`.
"""

from __future__ import annotations

import json
import math
import pathlib
import re
import shutil
import tempfile
import threading
import time
import uuid
from collections import OrderedDict

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from gazelayer import scene as scenes
from gazelayer.optics import EyeModel, prototype
from gazelayer.render import dof_image
from gazelayer.scene import DepthUnit, Scene
from gazelayer.web.encode import DEPTH_COLORMAP, colormap_png, colormap_stops, png_bytes
from gazelayer.web.schemas import LIMITS

__all__ = [
    "SceneStore",
    "UploadTooLarge",
    "UploadRefused",
    "UPLOAD_SUFFIXES",
    "MAX_FIELD_DEG",
    "MAX_DEPTH_DPT",
    "DEFAULT_MAX_STORED_BYTES",
]

_COLOUR, _DEPTH = "your colour image", "your depth map"

UPLOAD_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".npy", ".pfm")
"""File name endings accepted for uploaded colour and depth files (EXR, whose size cannot be
checked before decoding, only from the command line)."""

ACCEPTED_UPLOAD_DEPTH = (
    "accepted depth maps: .npy arrays, 16-bit PNG/TIFF or floating-point TIFF/PFM; the form's depth "
    "unit says what the values are (dpt, m or mm; left at 'as the file says': dpt for .npy and "
    "floating-point files, mm for 16-bit images)"
)
"""What an upload's depth map may be, in the upload form's terms (replaces the loader's
:data:`gazelayer.scene.ACCEPTED_DEPTH` in the messages of an upload: it names EXR, which the
form does not take)."""

MAX_UPLOAD_SIDE_PX = 4096
"""Largest width or height of an uploaded image, checked from its header before decoding (a
small compressed file can decode to gigabytes)."""


MAX_FIELD_DEG = 90.0
"""Widest field across of an uploaded scene, in degrees (the upload form's cap)."""

MAX_DEPTH_DPT = LIMITS.true_focus_dpt[1]
"""Nearest depth of an uploaded scene in dpt (10 dpt = 10 cm, about the eye's near point): a
depth map in the wrong unit (mm read as dpt) is refused instead of costing gigabytes of blur."""


DEFAULT_MAX_STORED_BYTES = 256 * 2**20
"""Default bound of an upload folder's contents in bytes (256 MiB)."""

_META = "meta.json"
_META_VERSION = 1


def mib(n_bytes: int) -> str:
    """A size in MiB for messages (``16 MiB``, ``0.0625 MiB``)."""
    return f"{n_bytes / 2**20:.4g} MiB"


class UploadTooLarge(ValueError):
    """An uploaded file exceeds the size limit."""


class UploadRefused(ValueError):
    """An uploaded file breaks one of the upload bounds (its message says which and what to do)."""


def _resample(scene: Scene, n_px: int) -> Scene:
    """``scene`` on ``n_px`` pixels across over the same field: colour area-averaged (or
    bilinear when enlarging), depth nearest-neighbour (so no depth that is not in the scene)."""
    h, w = scene.height, scene.width
    if n_px == w:
        return scene
    n_h = max(1, round(h * n_px / w))
    mode = "area" if n_px < w else "bilinear"
    kw = {} if mode == "area" else {"align_corners": False}
    color = F.interpolate(scene.color[None], size=(n_h, n_px), mode=mode, **kw)[0].clamp(0, 1)
    depth = F.interpolate(scene.depth_dpt[None, None], size=(n_h, n_px), mode="nearest-exact")[0, 0]
    return Scene(color.contiguous(), depth.contiguous(), scene.fov_rad, scene.name)


def _safe_stem(text: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_-]+", "-", pathlib.PurePath(text).stem).strip("-")[:32]
    return stem or "upload"


def _header_width(path: pathlib.Path, what: str) -> int | None:
    """Width in px of an uploaded image or ``.npy`` array from its header alone (``None`` for
    PFM, whose pixels the byte limit bounds); refuses more than :data:`MAX_UPLOAD_SIDE_PX` a side."""
    if path.suffix == ".npy":
        try:
            shape = np.load(path, mmap_mode="r", allow_pickle=False).shape  # reads the header only
        except (ValueError, OSError) as exc:
            raise UploadRefused(f"{what} is not a valid .npy array ({type(exc).__name__})") from None
        height, width = (tuple(int(n) for n in shape[:2]) + (1, 1))[:2]
    elif path.suffix == ".pfm":
        return None
    else:
        try:
            with Image.open(path) as im:
                width, height = im.size
        except (OSError, Image.DecompressionBombError):
            raise UploadRefused(f"{what} is not a readable image") from None
    if max(width, height) > MAX_UPLOAD_SIDE_PX:
        raise UploadRefused(f"{what} is {width}x{height} px; at most {MAX_UPLOAD_SIDE_PX} px a side")
    return width


def _suffix(filename: str, what: str) -> str:
    suffix = pathlib.PurePath(filename).suffix.lower()
    if suffix not in UPLOAD_SUFFIXES:
        raise UploadRefused(
            f"{what} must be a file ending in one of {', '.join(UPLOAD_SUFFIXES)}, got {filename!r}"
        )
    return suffix


def _in_your_words(message: str, color_path: pathlib.Path, depth_path: pathlib.Path) -> str:
    """``message`` with the store's file names replaced by "your colour image"/"your depth map"
    (and any other mention of the store's folder removed)."""
    for path, words in ((color_path, _COLOUR), (depth_path, _DEPTH)):
        for form in (repr(str(path)), str(path), repr(path.name), path.name):
            for role in ("colour file ", "color file ", "depth file ", ""):
                message = message.replace(role + form, words)
    message = message.replace(scenes.ACCEPTED_DEPTH, ACCEPTED_UPLOAD_DEPTH)
    return message.replace(str(color_path.parent) + "/", "").replace(str(color_path.parent), "")


def _check_field(width_px: int, fov_rad: float | None, stored_px: int) -> None:
    """Refuse an upload ``width_px`` across whose field (``fov_rad``, default the prototype's
    pitch) exceeds :data:`MAX_FIELD_DEG` or whose pitch at ``stored_px`` pixels across is finer
    than the prototype's back panel."""
    proto_pitch_deg = math.degrees(prototype().back.pitch_rad)
    fov_deg = width_px * proto_pitch_deg if fov_rad is None else math.degrees(fov_rad)
    if fov_deg > MAX_FIELD_DEG * (1 + 1e-9):
        raise UploadRefused(
            f"{_COLOUR} is {width_px} px across: at the prototype's pitch ({proto_pitch_deg:.4f}°/px) "
            f"that is a {fov_deg:.1f}° field, wider than the {MAX_FIELD_DEG:g}° the viewer accepts; "
            f"give its field across in degrees (at most {MAX_FIELD_DEG:g})"
        )
    pitch_deg = fov_deg / stored_px
    if pitch_deg < proto_pitch_deg * (1 - 1e-6):
        raise UploadRefused(
            f"a {fov_deg:.3g}° field over {stored_px} px is {pitch_deg:.4f}°/px, finer than the prototype's "
            f"back panel ({proto_pitch_deg:.4f}°/px), which the display cannot show; give a field of at least "
            f"{proto_pitch_deg * stored_px:.3g}° (or leave it empty for the prototype's pitch)"
        )


def _check_depths(scene: Scene) -> None:
    """Refuse an uploaded scene with depths nearer than :data:`MAX_DEPTH_DPT`."""
    near = scene.depth_range_dpt[1]
    if near > MAX_DEPTH_DPT:
        raise UploadRefused(
            f"{_DEPTH} reaches {near:.4g} dpt ({100 / near:.3g} cm); the viewer accepts depths of "
            f"0–{MAX_DEPTH_DPT:g} dpt (optical infinity to {100 / MAX_DEPTH_DPT:g} cm): choose the "
            "depth unit its values are in (dpt, m or mm)"
        )


class SceneStore:
    """Scenes by name, each kept at the full size and made at any other size on demand.

    Args:
        full_px: pixels across of the full-size scenes.
        fov_rad: field across of the built-in scenes in rad (a centred window of the headset's
            field); ``None``: ``full_px`` times the prototype's back-panel pitch.
        max_uploads: uploaded scenes kept (the oldest is dropped first), in memory and in the
            upload folder.
        builtins: offer the scenes by name (:func:`gazelayer.scene.names`: the built-ins and the
            Middlebury scene).
        middlebury_scale: scale of the Middlebury miniature (every dpt x 1/scale).
        upload_dir: the folder uploads are kept in across restarts (created at the first
            upload; the pairs already in it are offered again, oldest first); ``None``: a
            temporary folder, emptied at once and removed by :meth:`close` (uploads last as long
            as the store).
        max_stored_bytes: bound of the upload folder's files in bytes (the oldest pairs are
            deleted beyond it; the newest pair always stays).
        max_truths: ground-truth images kept (:meth:`ground_truth`, one per scene, size, focus).
    """

    def __init__(
        self,
        full_px: int,
        fov_rad: float | None = None,
        *,
        max_uploads: int = 8,
        builtins: bool = True,
        middlebury_scale: float = scenes.MIDDLEBURY_SCALE,
        upload_dir: str | pathlib.Path | None = None,
        max_stored_bytes: int = DEFAULT_MAX_STORED_BYTES,
        max_truths: int = 64,
    ) -> None:
        if not (isinstance(full_px, int) and full_px > 0):
            raise ValueError(f"full_px must be a positive int, got {full_px!r}")
        if fov_rad is not None and not (isinstance(fov_rad, (int, float)) and 0 < fov_rad < math.pi):
            raise ValueError(f"fov_rad must be an angle in (0, pi) rad or None, got {fov_rad!r}")
        for label, v in (
            ("max_uploads", max_uploads),
            ("max_stored_bytes", max_stored_bytes),
            ("max_truths", max_truths),
        ):
            if isinstance(v, bool) or not (isinstance(v, int) and v > 0):
                raise ValueError(f"{label} must be a positive int, got {v!r}")
        if not (
            isinstance(middlebury_scale, (int, float))
            and math.isfinite(middlebury_scale)
            and middlebury_scale > 0
        ):
            raise ValueError(f"middlebury_scale must be > 0, got {middlebury_scale!r}")
        if upload_dir is not None and not isinstance(upload_dir, (str, pathlib.Path)):
            raise ValueError(f"upload_dir must be a path or None, got {type(upload_dir).__name__}")
        self.full_px = full_px
        self.fov_rad = fov_rad
        self.middlebury_scale = float(middlebury_scale)
        self.upload_dir = None if upload_dir is None else pathlib.Path(upload_dir)
        self.max_stored_bytes = max_stored_bytes
        self._max_uploads = max_uploads
        self._max_truths = max_truths
        self._sources: OrderedDict[str, str] = OrderedDict()  # name -> "builtin" | "file" | "upload"
        self._depth_read: dict[str, tuple[str, str]] = {}  # an upload -> (its unit, how it was read)
        self._stored: dict[str, pathlib.Path] = {}  # an upload kept in the upload folder -> its folder
        self._full: dict[str, Scene] = {}
        self._sized: OrderedDict[tuple[str, int], Scene] = OrderedDict()
        self._truth: OrderedDict[tuple, torch.Tensor] = OrderedDict()
        self._lock = threading.RLock()
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._counter = 0
        self._tokens: dict[str, int] = {}  # name -> serial, new for every scene added
        self.skipped: list[str] = []  # stored uploads that could not be offered again, and why
        if builtins:
            for name in scenes.names():
                self._sources[name] = "builtin"
                self._tokens[name] = self._next()
        if self.upload_dir is not None:
            self._reload_stored()

    def _next(self) -> int:
        self._counter += 1
        return self._counter

    # -- lookup -----------------------------------------------------------------------------
    def __contains__(self, name: object) -> bool:
        with self._lock:
            return name in self._sources

    def names(self) -> list[str]:
        with self._lock:
            return list(self._sources)

    def token(self, name: str) -> int:
        """A number that identifies the scene now called ``name`` (a later scene of the same name
        gets another): the key of cached results. ``KeyError`` if unknown."""
        with self._lock:
            return self._tokens[name]

    def full(self, name: str) -> Scene:
        """The full-size scene ``name`` (``KeyError`` if unknown)."""
        with self._lock:
            if name not in self._sources:
                raise KeyError(name)
            if name not in self._full:
                self._full[name] = self._named(name, self.full_px, self.fov_rad)
            return self._full[name]

    def at_size(self, name: str, n_px: int) -> Scene:
        """Scene ``name`` on ``n_px`` pixels across over its full-size field (cached)."""
        with self._lock:
            key = (name, n_px)
            if key in self._sized:
                self._sized.move_to_end(key)
                return self._sized[key]
            full = self.full(name)
            if n_px == full.width:
                out = full
            elif self._sources[name] == "builtin":  # rendered anew: sharp at any size
                out = self._named(name, n_px, full.fov_rad)
            else:
                out = _resample(full, n_px)
            self._sized[key] = out
            while len(self._sized) > 16:
                self._sized.popitem(last=False)
            return out

    def _named(self, name: str, n_px: int, fov_rad: float | None) -> Scene:
        return scenes.named(name, n_px, fov_rad, middlebury_scale=self.middlebury_scale)

    def ground_truth(self, name: str, n_px: int, focus_dpt: float, eye: EyeModel) -> torch.Tensor:
        """The depth-of-field image (:func:`gazelayer.render.dof_image`) of scene ``name`` at
        ``n_px`` for an eye focused at ``focus_dpt`` dpt, cached per scene, size and focus (the
        last ``max_truths``): it does not depend on the display or the tracker, and a scrub back
        and forth meets the same focus values again."""
        key = (name, n_px, float(focus_dpt), eye)
        with self._lock:
            if key in self._truth:
                self._truth.move_to_end(key)
                return self._truth[key]
            sized = self.at_size(name, n_px)
        image = dof_image(sized, float(focus_dpt), eye)
        with self._lock:
            if name in self._sources:
                self._truth[key] = image
                while len(self._truth) > self._max_truths:
                    self._truth.popitem(last=False)
        return image

    def image_png(self, name: str) -> bytes:
        """The full-size all-in-focus colour image of ``name`` as an sRGB PNG."""
        return png_bytes(self.full(name).color)

    def depth_png(self, name: str) -> bytes:
        """The full-size depth map of ``name`` as a PNG through :data:`DEPTH_COLORMAP`, from its
        farthest depth (first colour) to its nearest (last colour)."""
        s = self.full(name)
        far, near = s.depth_range_dpt
        return colormap_png(s.depth_dpt, far, near, DEPTH_COLORMAP)

    def describe_one(self, name: str) -> dict:
        s = self.full(name)
        far, near = s.depth_range_dpt
        unit, how = self._depth_read.get(name, (None, None))
        return {
            "name": name,
            "source": self._sources[name],
            "width_px": s.width,
            "height_px": s.height,
            "fov_deg": math.degrees(s.fov_rad),
            "fov_y_deg": math.degrees(s.fov_rad * s.height / s.width),
            "pitch_vs_prototype": s.pitch_rad / prototype().back.pitch_rad,
            "pitch_deg": math.degrees(s.pitch_rad),
            "far_dpt": far,
            "near_dpt": near,
            "depth_colormap": colormap_stops(DEPTH_COLORMAP),
            "depth_unit": unit,  # an upload: the unit its depth values were read in (dpt, m, mm)
            "depth_read_as": how,  # and how, in words
            "kept": name in self._stored,  # an upload kept in the upload folder (offered after a restart)
        }

    def describe(self) -> list[dict]:
        return [self.describe_one(n) for n in self.names()]

    # -- adding -----------------------------------------------------------------------------
    def add(self, scene: Scene, name: str, source: str = "file") -> str:
        """Offer ``scene`` under a unique name derived from ``name``; returns that name."""
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
        with self._lock:
            base = _safe_stem(name)
            unique, k = base, 2
            while unique in self._sources:
                unique, k = f"{base}-{k}", k + 1
            self._sources[unique] = source
            self._tokens[unique] = self._next()
            self._full[unique] = _resample(scene, self.full_px) if scene.width > self.full_px else scene
            if source == "upload":
                self._bound_uploads()
            return unique

    def _forget(self, name: str) -> None:
        self._sources.pop(name, None)
        self._depth_read.pop(name, None)
        self._tokens.pop(name, None)
        self._full.pop(name, None)
        folder = self._stored.pop(name, None)
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
        for cache in (self._sized, self._truth):
            for key in [k for k in cache if k[0] == name]:
                del cache[key]

    def _bound_uploads(self) -> None:
        """Drop the oldest uploads beyond ``max_uploads``, and the oldest kept ones while the
        upload folder holds more than ``max_stored_bytes`` (the newest always stays)."""
        uploads = [n for n, s in self._sources.items() if s == "upload"]
        for old in uploads[: max(0, len(uploads) - self._max_uploads)]:
            self._forget(old)
        kept = [n for n in self._sources if n in self._stored]
        sizes = {n: sum(f.stat().st_size for f in self._stored[n].iterdir() if f.is_file()) for n in kept}
        total = sum(sizes.values())
        for old in kept[:-1]:
            if total <= self.max_stored_bytes:
                break
            total -= sizes[old]
            self._forget(old)

    def add_files(
        self,
        color_path: str,
        depth_path: str,
        name: str | None = None,
        fov_rad: float | None = None,
        source: str = "file",
    ) -> str:
        """Load an RGB-D pair with :func:`gazelayer.scene.load_rgbd` (its file conventions; field
        ``fov_rad`` across, default the prototype's pitch) and offer it; returns its name."""
        loaded = scenes.load_rgbd(color_path, depth_path, fov_rad=fov_rad)
        return self.add(loaded, name or pathlib.Path(color_path).stem, source)

    def _incoming(self) -> pathlib.Path:
        """A new empty folder for one upload's files: in the upload folder (moved to its place
        once accepted) or in the temporary folder."""
        with self._lock:
            if self.upload_dir is None:
                if self._tmp is None:
                    self._tmp = tempfile.TemporaryDirectory(prefix="gazelayer-web-")
                return pathlib.Path(self._tmp.name)
            folder = self.upload_dir / f".incoming-{uuid.uuid4().hex[:12]}"
        folder.mkdir(parents=True)
        return folder

    def add_upload(
        self,
        color: bytes,
        color_filename: str,
        depth: bytes,
        depth_filename: str,
        name: str | None = None,
        fov_rad: float | None = None,
        depth_unit: DepthUnit | None = None,
    ) -> str:
        """An uploaded RGB-D pair: written into this store's folder under names of its own,
        loaded (its depth values in ``depth_unit``; ``None``: the file kind's default), checked
        against the upload bounds (module docstring) and kept in the upload folder, or deleted
        when there is none; returns the new scene's name. ``ValueError`` (speaking of "your
        colour image" and "your depth map") if unreadable or out of bounds."""
        if depth_unit is not None and not isinstance(depth_unit, DepthUnit):
            raise ValueError(f"depth_unit must be a DepthUnit or None, got {depth_unit!r}")
        c_suffix = _suffix(color_filename, _COLOUR)
        d_suffix = _suffix(depth_filename, _DEPTH)
        folder = self._incoming()
        keep = self.upload_dir is not None
        serial = "" if keep else f"{self._next()}-"
        c_path, d_path = folder / f"{serial}color{c_suffix}", folder / f"{serial}depth{d_suffix}"
        accepted = False
        try:
            c_path.write_bytes(color)
            d_path.write_bytes(depth)
            loaded, how = _read_upload(c_path, d_path, fov_rad, depth_unit, self.full_px)
            accepted = True
        finally:
            if not keep:
                c_path.unlink(missing_ok=True)
                d_path.unlink(missing_ok=True)
            elif not accepted:
                shutil.rmtree(folder, ignore_errors=True)
        unit = depth_unit.value if depth_unit is not None else how[0]
        with self._lock:
            added = self.add(loaded, name or color_filename, "upload")
            self._depth_read[added] = (unit, how[1])
            if keep:
                meta = {
                    "version": _META_VERSION,
                    "name": added,
                    "color": c_path.name,
                    "depth": d_path.name,
                    "fov_rad": fov_rad,
                    "depth_unit": None if depth_unit is None else depth_unit.value,
                    "stored_at": time.time(),
                }
                (folder / _META).write_text(json.dumps(meta), encoding="utf-8")
                final = self.upload_dir / f"{int(time.time() * 1000):013d}-{uuid.uuid4().hex[:8]}"
                folder.rename(final)
                self._stored[added] = final
            self._bound_uploads()
        return added

    def _reload_stored(self) -> None:
        """Offer again the pairs kept in the upload folder, oldest first (a pair that no longer
        loads is deleted and named in :attr:`skipped`)."""
        if not self.upload_dir.is_dir():
            return
        entries = []
        for folder in sorted(self.upload_dir.iterdir()):
            if folder.name.startswith(".incoming-") and folder.is_dir():
                shutil.rmtree(folder, ignore_errors=True)  # an upload cut short
                continue
            try:
                meta = json.loads((folder / _META).read_text(encoding="utf-8"))
                entries.append((float(meta["stored_at"]), folder, meta))
            except (OSError, ValueError, KeyError, TypeError):
                continue  # not ours: left alone
        for _, folder, meta in sorted(entries, key=lambda e: e[0]):
            try:
                unit = None if meta.get("depth_unit") is None else DepthUnit(meta["depth_unit"])
                fov = meta.get("fov_rad")
                loaded, how = _read_upload(
                    folder / meta["color"], folder / meta["depth"], fov, unit, self.full_px
                )
            except (ValueError, OSError, KeyError, TypeError) as exc:
                self.skipped.append(f"{meta.get('name', folder.name)}: {exc}")
                shutil.rmtree(folder, ignore_errors=True)
                continue
            with self._lock:
                added = self.add(loaded, str(meta.get("name") or folder.name), "upload")
                self._depth_read[added] = (unit.value if unit is not None else how[0], how[1])
                self._stored[added] = folder
                self._bound_uploads()

    def close(self) -> None:
        """Remove the temporary folder (idempotent); the upload folder stays."""
        with self._lock:
            if self._tmp is not None:
                self._tmp.cleanup()
                self._tmp = None


def _read_upload(
    c_path: pathlib.Path,
    d_path: pathlib.Path,
    fov_rad: float | None,
    depth_unit: DepthUnit | None,
    full_px: int,
) -> tuple[Scene, tuple[str, str]]:
    """An uploaded pair read and checked against the upload bounds: ``(scene, (unit, how))``
    (the unit its depth values were read in and :meth:`gazelayer.scene.DepthFile.how`)."""
    try:
        width = _header_width(c_path, _COLOUR)
        _header_width(d_path, _DEPTH)
        if width is not None:  # before decoding megapixels
            _check_field(width, fov_rad, min(width, full_px))
        loaded, depth_file = scenes.read_rgbd(c_path, d_path, depth_unit, fov_rad=fov_rad)
    except UploadRefused:
        raise
    except (ValueError, OSError, RuntimeError, TypeError, KeyError) as exc:  # unreadable contents
        msg = _in_your_words(str(exc), c_path, d_path)
        raise ValueError(f"could not read the uploaded RGB-D pair: {msg}") from None
    _check_field(loaded.width, fov_rad, min(loaded.width, full_px))
    _check_depths(loaded)
    return loaded, (depth_file.unit.value, depth_file.how())
