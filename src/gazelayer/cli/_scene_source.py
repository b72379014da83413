"""The command line's scene source: ``--scene NAME`` (with ``--middlebury-scale``) or ``--color
FILE --depth FILE`` (``--depth-unit``) and ``--fov-deg``, and the one loader of them
(:func:`load_scene`, :func:`load_depth_source`). Re-exported by :mod:`gazelayer.cli.options`;
not a command (the leading underscore keeps it out of the command discovery). Imports no
numerics until a scene is loaded."""

from __future__ import annotations

import argparse
import math
import sys

from gazelayer.cli._base import bad_input, require
from gazelayer.errors import InputError

__all__ = [
    "BUILTIN_SCENES",
    "SCENE_NAMES",
    "MIDDLEBURY_SCALE",
    "DEPTH_UNITS",
    "add_scene_source",
    "add_middlebury_scale",
    "MIDDLEBURY_SCALES",
    "middlebury_scale",
    "scene_name",
    "note",
    "load_scene",
    "check_pitch",
    "check_scene",
    "load_depth_source",
]

#: gazelayer.scene.builtin_names(), repeated so that --help does not import torch
BUILTIN_SCENES = ("hall", "shelf", "candle")


#: gazelayer.scene.names(): every scene name
SCENE_NAMES = (*BUILTIN_SCENES, "middlebury")


#: gazelayer.scene.MIDDLEBURY_SCALE
MIDDLEBURY_SCALE = 0.25


DEPTH_UNITS = ("dpt", "m", "mm")


def add_scene_source(
    parser: argparse.ArgumentParser,
    *,
    default: str | None = None,
    required: bool = False,
    depth_only: bool = False,
    files: bool = True,
    fov: bool = True,
    fov_help: str = "field across the scene's width in degrees (default: the prototype's pitch, "
    "46 deg per 1440 px)",
):
    """``--scene NAME | --color FILE --depth FILE`` with ``--depth-unit``, ``--middlebury-scale``
    and (with ``fov``) ``--fov-deg``; read them with :func:`load_scene`. With ``depth_only`` the
    source is ``--scene NAME | --depth FILE`` (a depth map; :func:`load_depth_source`); without
    ``files`` it is a name only (:func:`scene_name`). Returns the mutually exclusive group of the
    sources (a command may add one of its own)."""
    group = parser.add_argument_group(
        "scene source",
        "a scene by name"
        + ("" if not files else ", or your own " + ("depth map" if depth_only else "RGB-D files")),
    )
    exclusive = group.add_mutually_exclusive_group(required=required)
    exclusive.add_argument(
        "--scene",
        metavar="NAME",
        default=None,
        help=f"a scene by name: {', '.join(SCENE_NAMES)}" + (f" (default {default})" if default else ""),
    )
    depth_help = "depth map: .npy (dpt), 16-bit PNG/TIFF (mm) or float TIFF/EXR/PFM (dpt); see --depth-unit"
    if not files:
        pass
    elif depth_only:
        exclusive.add_argument("--depth", metavar="FILE", default=None, help=depth_help)
    else:
        exclusive.add_argument(
            "--color",
            metavar="FILE",
            default=None,
            help="your colour image (PNG/JPEG/TIFF sRGB, or EXR/PFM linear); needs --depth",
        )
        group.add_argument("--depth", metavar="FILE", default=None, help=depth_help + "; goes with --color")
    if files:
        group.add_argument(
            "--depth-unit",
            choices=DEPTH_UNITS,
            default=None,
            help="unit of the depth file's values (default: mm for 16-bit images, dpt otherwise)",
        )
    add_middlebury_scale(group)
    if fov:
        group.add_argument("--fov-deg", type=float, default=None, metavar="DEG", help=fov_help)
    parser.set_defaults(scene_default=default, scene_fov=fov)
    return exclusive


def add_middlebury_scale(parser) -> None:
    """``--middlebury-scale S``: the Middlebury miniature's scale (read by :func:`middlebury_scale`)."""
    parser.add_argument(
        "--middlebury-scale",
        type=float,
        default=MIDDLEBURY_SCALE,
        metavar="S",
        help=f"scale of the Middlebury miniature, every dpt x 1/S (default {MIDDLEBURY_SCALE:g}: 0.8-1.9 dpt)",
    )


MIDDLEBURY_SCALES = (0.025, 1000.0)
"""The Middlebury miniature's scales accepted: at 0.025 the scene reaches 19 dpt (its nearest
point, 0.474 dpt at scale 1, times 1/scale; nothing nearer than 20 dpt can be seen)."""


def middlebury_scale(args: argparse.Namespace) -> float:
    """``--middlebury-scale``, checked: in :data:`MIDDLEBURY_SCALES`."""
    scale = args.middlebury_scale
    lo, hi = MIDDLEBURY_SCALES
    require(
        math.isfinite(scale) and lo <= scale <= hi,
        f"--middlebury-scale must lie in [{lo:g}, {hi:g}] (every dpt x 1/S; below {lo:g} the scene comes "
        f"nearer than 5 cm), got {scale:g}",
    )
    return scale


def _fov_rad(args, fov_rad: float | None) -> float | None:
    fov_deg = getattr(args, "fov_deg", None) if args.scene_fov else None
    if fov_deg is None:
        return fov_rad
    require(math.isfinite(fov_deg) and 0 < fov_deg < 180, f"--fov-deg must lie in (0, 180), got {fov_deg:g}")
    return math.radians(fov_deg)


def scene_name(args) -> str:
    """The scene name the options give (``--scene`` or the command's default), checked."""
    name = args.scene or args.scene_default
    require(name is not None, "give a scene: --scene NAME or your own files")
    require(name in SCENE_NAMES, f"--scene must be one of {', '.join(SCENE_NAMES)}, got {name!r}")
    middlebury_scale(args)
    return name


def _depth_unit(args):
    from gazelayer.scene import DepthUnit

    return None if args.depth_unit is None else DepthUnit(args.depth_unit)


def note(text: str) -> None:
    """A line of information on standard error (``gazelayer: TEXT``), never on the JSON's stream."""
    print(f"gazelayer: {text}", file=sys.stderr)


def load_scene(
    args: argparse.Namespace, n_px: int, *, fov_rad: float | None = None, device=None, min_px: int = 1
):
    """The :class:`gazelayer.scene.Scene` the scene-source options name.

    Args:
        args: parsed options of a parser with :func:`add_scene_source`.
        n_px: pixels across of a scene by name (files keep their own size).
        fov_rad: field of a scene by name, or of the files, when ``--fov-deg`` is not given
            (default: the prototype's pitch).
        device: torch device of the tensors.
        min_px: the smallest side the command can work with (the user's files are checked
            before any work).

    The unit the depth file was read in is stated on standard error (:meth:`DepthFile.note`).

    Raises:
        InputError: a missing or extra option, an unknown name, an unreadable file (the loader's
            message, prefixed with the options), files smaller than ``min_px``.
    """
    from gazelayer import scene

    fov = _fov_rad(args, fov_rad)
    color, depth = getattr(args, "color", None), getattr(args, "depth", None)
    if color is not None:
        require(depth is not None, "--color needs --depth")
        with bad_input("--color/--depth"):
            sc, depth_file = scene.read_rgbd(color, depth, _depth_unit(args), fov, device=device)
        note(depth_file.note() + ("; --depth-unit changes it" if depth_file.assumed else ""))
        require(
            min(sc.height, sc.width) >= min_px,
            f"--color/--depth: the images are {sc.width}x{sc.height} px; this command needs at least "
            f"{min_px} px a side",
        )
        check_scene(sc.depth_dpt, sc.pitch_rad, f"--depth {depth!r}", unit_hint=True)
        return sc
    require(depth is None, "--depth goes with --color (or give --scene NAME)")
    require(getattr(args, "depth_unit", None) is None, "--depth-unit goes with --color/--depth")
    name = scene_name(args)
    if fov is not None:
        check_pitch(fov / n_px, f"--fov-deg {math.degrees(fov):g} over {n_px} px")
    from gazelayer import cost

    cost.check(cost.scene_cost(n_px))
    sc = scene.named(name, n_px, fov, middlebury_scale=args.middlebury_scale, device=device)
    check_scene(
        sc.depth_dpt,
        sc.pitch_rad,
        f"--scene {name}" + (" --middlebury-scale" if name == "middlebury" else ""),
    )
    return sc


def check_pitch(pitch_rad: float, what: str) -> None:
    """A scene's pixel pitch, checked: not finer than :data:`gazelayer.cost.MIN_PITCH_RAD`."""
    from gazelayer.cost import MIN_PITCH_RAD

    require(
        pitch_rad >= MIN_PITCH_RAD,
        f"{what}: pixels of {math.degrees(pitch_rad) * 60:.3g} arcmin are finer than the "
        f"{math.degrees(MIN_PITCH_RAD) * 60:g} arcmin accepted (a tenth of what the eye resolves)",
    )


def check_scene(depth_dpt, pitch_rad: float | None, what: str, *, unit_hint: bool = False) -> None:
    """A scene's depth and pitch, checked against the physics (:mod:`gazelayer.cost`): no depth
    nearer than ``MAX_SCENE_DPT`` (with ``unit_hint``, the message asks whether the file's unit
    is right), no pixel finer than ``MIN_PITCH_RAD``."""
    from gazelayer.cost import MAX_SCENE_DPT

    if pitch_rad is not None:
        check_pitch(pitch_rad, what)
    near = float(depth_dpt.max())
    if near > MAX_SCENE_DPT:
        hint = " Is the file in the unit it was read in? (--depth-unit dpt, m or mm)" if unit_hint else ""
        raise InputError(
            f"{what}: the scene reaches {near:.4g} dpt ({100 / near:.3g} cm from the eye); nothing nearer than "
            f"{MAX_SCENE_DPT:g} dpt ({100 / MAX_SCENE_DPT:g} cm) can be seen.{hint}"
        )


def load_depth_source(args: argparse.Namespace, n_px: int, *, fov_rad: float | None = None):
    """``(depth_dpt (H, W), label, fov_rad)`` of a depth-only scene source (``depth_only``):
    ``--depth FILE`` (field: ``--fov-deg``, else ``fov_rad``, else the file's width at the
    prototype's pitch, as :func:`load_scene` reads colour and depth files) or ``--scene NAME``.
    The unit the depth file was read in is stated on standard error."""
    from gazelayer import scene

    if args.depth is not None:
        fov = _fov_rad(args, fov_rad)
        with bad_input("--depth"):
            depth_file = scene.read_depth(args.depth, _depth_unit(args))
        note(depth_file.note() + ("; --depth-unit changes it" if depth_file.assumed else ""))
        fov = fov if fov is not None else scene.prototype_fov_rad(depth_file.depth_dpt.shape[1])
        check_scene(
            depth_file.depth_dpt,
            fov / depth_file.depth_dpt.shape[1],
            f"--depth {args.depth!r}",
            unit_hint=True,
        )
        return depth_file.depth_dpt, str(args.depth), fov
    sc = load_scene(args, n_px)
    return sc.depth_dpt, f"scene {sc.name!r}", sc.fov_rad
