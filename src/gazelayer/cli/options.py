"""The command line's shared vocabulary: one spelling, one meaning and one set of messages for the
options every command has in common.

* **scene source** (:func:`add_scene_source`, :func:`load_scene`): ``--scene NAME`` (a built-in
  scene or ``middlebury``, with ``--middlebury-scale``) or ``--color FILE --depth FILE``
  (``--depth-unit``), and ``--fov-deg``; ``gazelayer focus`` takes a depth map alone
  (``--depth FILE``);
* ``--size PX`` (:func:`add_size`): back-panel pixels across;
* ``--gaze-deg X Y`` (:func:`add_gaze`): a gaze direction in degrees, x right, y down;
* ``--accuracy-deg DEG`` (:func:`add_accuracy`): the eye tracker's accuracy;
* ``--json FILE`` (:func:`add_json`, :func:`write_json`): the machine-readable result; ``-`` is
  standard output, and then the human-readable report goes to standard error;
* ``--out DIR`` (:func:`add_out`, :func:`out_dir`): the folder a command writes its files into.

Boundaries. Bad input is an :class:`gazelayer.checks.InputError` raised here or in a command's
own checks, answered by ``gazelayer`` with one line and exit status 2; anything else escaping a
command is a bug (reported with its traceback, exit status 1). Every value the numerics would
refuse is therefore checked at the boundary first (:func:`require`, :func:`bad_input`), and every
path the program writes goes through :func:`output_path` (the one place for output-path checks;
:func:`write_text` writes atomically).

Old spellings (``--n-px``, ``--gaze-deg=X,Y``, a bare ``--json`` meaning standard output,
``render --scale``, ``calibrate --out FILE``, the architecture name ``static``) still work for
this release and print a deprecation warning on standard error.

This module imports no numerics (``--help`` stays fast); the names it offers are checked against
the registries they mirror by the tests. The scene source lives in :mod:`gazelayer.cli._scene_source`
and the boundary checks in :mod:`gazelayer.cli._base`; both are re-exported here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
from collections.abc import Callable
from typing import Any

from gazelayer import atomic
from gazelayer.cli._base import bad_input, deprecated, os_error, require
from gazelayer.cli._scene_source import (
    BUILTIN_SCENES,
    DEPTH_UNITS,
    MIDDLEBURY_SCALE,
    MIDDLEBURY_SCALES,
    SCENE_NAMES,
    add_middlebury_scale,
    add_scene_source,
    check_pitch,
    check_scene,
    load_depth_source,
    load_scene,
    middlebury_scale,
    note,
    scene_name,
)
from gazelayer.errors import InputError

__all__ = [
    "InputError",
    "DEPTH_UNITS",
    "MIDDLEBURY_SCALE",
    "MIDDLEBURY_SCALES",
    "Formatter",
    "add_command",
    "INTERACTIVE_MAX_SECONDS",
    "max_seconds_arg",
    "SCENE_NAMES",
    "BUILTIN_SCENES",
    "ARCHITECTURE_NAMES",
    "STDOUT",
    "add_scene_source",
    "load_scene",
    "load_depth_source",
    "note",
    "check_scene",
    "check_pitch",
    "scene_name",
    "add_middlebury_scale",
    "middlebury_scale",
    "add_size",
    "DEFAULT_SIZE_PX",
    "size_px",
    "MAX_SIZE_PX",
    "add_gaze",
    "gaze_rad",
    "add_accuracy",
    "accuracy_deg",
    "ACCURACY_DEG",
    "int_in",
    "MAX_ITERATIONS",
    "seed",
    "focus_dpt",
    "add_vergence",
    "vergence_dpt",
    "add_architectures",
    "check_scheduler",
    "check_device",
    "available_cpus",
    "capped_workers",
    "add_json",
    "json_target",
    "report_stream",
    "write_json",
    "add_plot",
    "add_out",
    "out_dir",
    "output_path",
    "check_output_file",
    "check_output_folder",
    "check_outputs",
    "write_text",
    "finite_json",
    "os_error",
    "require",
    "bad_input",
    "deprecated",
]

#: the values of gazelayer.displays.DisplayKind
ARCHITECTURE_NAMES = (
    "ours",
    "varifocal",
    "static_lf",
    "conventional",
    "ours_varifocal",
    "ours_panel_aligned",
    "ours_layered",
)
_RENAMED_ARCHITECTURES = {"static": "static_lf"}
#: gazelayer.scene.MAX_IMAGE_PX: the largest image side (px) a command works on
MAX_SIZE_PX = 8192

STDOUT = "-"
"""The ``--json`` value meaning standard output."""

_BARE = object()  # a bare --json (deprecated)


# ----------------------------------------------------------------------------------------------
# parsers and help


class _Gaze(argparse.Action):
    """``--gaze-deg X Y`` (and the deprecated ``--gaze-deg=X,Y``) -> ``(x, y)`` in degrees."""

    def __call__(self, parser, namespace, values, option_string=None):
        parts = list(values)
        if len(parts) == 1 and "," in parts[0]:
            deprecated(f"{option_string}=X,Y", f"{option_string} X Y")
            parts = parts[0].split(",")
        try:
            x, y = (float(v) for v in parts)
        except ValueError:
            parser.error(f"{option_string} takes two angles X Y in degrees, got {' '.join(values)!r}")
        if not (math.isfinite(x) and math.isfinite(y)):
            parser.error(f"{option_string} angles must be finite, got {' '.join(values)!r}")
        setattr(namespace, self.dest, (x, y))


class _Json(argparse.Action):
    """``--json FILE`` / ``--json -``; a bare ``--json`` (deprecated) means standard output."""

    def __call__(self, parser, namespace, values, option_string=None):
        if values is _BARE:
            deprecated(f"{option_string} without FILE", f"{option_string} - (standard output)")
            values = STDOUT
        setattr(namespace, self.dest, values)


class _Renamed(argparse.Action):
    """A deprecated spelling of another option: warns, then stores into its ``dest``."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        deprecated(option_string, self.new)
        setattr(namespace, self.dest, values)


class Formatter(argparse.HelpFormatter):
    """The help layout of every command: paragraphs are wrapped, blocks whose lines are indented
    (examples) are kept as written, and the shared options show their metavars (``X Y``, ``FILE``)."""

    def _fill_text(self, text, width, indent):
        blocks = []
        for block in text.split("\n\n"):
            lines = block.splitlines()
            if any(line.startswith(" ") for line in lines):
                blocks.append("\n".join(indent + line for line in lines))
            else:
                blocks.append(super()._fill_text(block, width, indent))
        return "\n\n".join(blocks)

    def _format_args(self, action, default_metavar):
        if isinstance(action, _Gaze):
            return "X Y"
        if isinstance(action, _Json):
            return "FILE"
        return super()._format_args(action, default_metavar)


OUTPUT = "output"
"""The title of the help section of ``--out``, ``--json`` and ``--plot``."""


def _group(parser: argparse.ArgumentParser, title: str):
    """The parser's argument group ``title`` (made once), so shared options share a help section."""
    for g in parser._action_groups:
        if g.title == title:
            return g
    return parser.add_argument_group(title)


INTERACTIVE_MAX_SECONDS = 300.0
"""The default ``--max-seconds`` of the interactive commands (``demo``, ``simulate``, ``render``,
``focus``, ``calibrate``): five minutes. The benchmarks and studies (``bench``, ``evaluate``,
``report``), ``run`` and ``serve`` have no default limit (they are long by design); their
estimates are checked when a limit is set."""


def max_seconds_arg(text: str) -> float:
    """``--max-seconds``: a positive, finite number of seconds, or ``none`` (``inf``: no limit)."""
    if text.strip().lower() in ("none", "inf", "unlimited"):
        return math.inf
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds or 'none', got {text!r}")
    return value


def add_command(
    subparsers,
    name: str,
    *,
    help: str,
    description: str,
    epilog: str | None = None,
    max_seconds: float | None = None,
):
    """A command's parser, with the shared :class:`Formatter` and ``--max-seconds`` (default
    ``max_seconds``, e.g. :data:`INTERACTIVE_MAX_SECONDS`; ``None``: no limit unless
    ``$GAZELAYER_MAX_SECONDS`` sets one). ``gazelayer`` refuses a command whose estimated time
    exceeds it before the work, and stops one that runs past it (exit status 2)."""
    p = subparsers.add_parser(
        name, help=help, description=description, epilog=epilog, formatter_class=Formatter
    )
    default = "none" if max_seconds is None else f"{max_seconds:g}"
    p.add_argument(
        "--max-seconds",
        type=max_seconds_arg,
        default=None,
        metavar="S",
        help=f"the most wall time the command may take (default: $GAZELAYER_MAX_SECONDS, else {default}); "
        "a larger estimate is refused before the work, with the counts that drive it, and a run past "
        "it is stopped without leaving half-written files; 'none': no limit",
    )
    p.set_defaults(max_seconds_default=max_seconds)
    return p


# ----------------------------------------------------------------------------------------------
# the scene source


# ----------------------------------------------------------------------------------------------
# sizes, gaze, tracker, architectures


DEFAULT_SIZE_PX = 256
"""The one default ``--size`` of ``demo``, ``simulate``, ``render``, ``serve`` and ``bench``: 256
back-panel pixels, an 8.2 deg window of the prototype's field at its pitch (46 deg / 1440 px) --
the size of ``focus``'s examples and of the reported benchmarks (256, 720, 1440); ``run`` drives
a smaller window (96) by default, where every frame is decomposed."""


def add_size(
    parser: argparse.ArgumentParser, default: int = DEFAULT_SIZE_PX, *, what: str | None = None
) -> None:
    """``--size PX`` (and the deprecated ``--n-px``), default :data:`DEFAULT_SIZE_PX`."""
    parser.add_argument(
        "--size",
        type=int,
        default=default,
        metavar="PX",
        help=what
        or f"back-panel pixels across, a window of the prototype's field at its pitch (default {default}; "
        "1440 is the full 46 deg field)",
    )
    parser.add_argument(
        "--n-px", dest="size", type=int, action=_Renamed, new="--size", help=argparse.SUPPRESS
    )


def size_px(args: argparse.Namespace, minimum: int = 1, what: str = "--size") -> int:
    """``--size``, checked: an int in ``[minimum, MAX_SIZE_PX]``."""
    n = args.size
    require(
        minimum <= n <= MAX_SIZE_PX,
        f"{what} must lie in {minimum}..{MAX_SIZE_PX} px (the largest image accepted), got {n}",
    )
    return n


def add_gaze(parser: argparse.ArgumentParser, *, default, help: str) -> None:
    """``--gaze-deg X Y``: degrees from the field centre, x right, y down (``gaze_rad`` reads it)."""
    parser.add_argument("--gaze-deg", nargs="+", action=_Gaze, default=default, metavar="X", help=help)


def gaze_rad(args: argparse.Namespace) -> tuple[float, float] | None:
    """``--gaze-deg`` in rad (``None`` if not given and without a default)."""
    if args.gaze_deg is None:
        return None
    return math.radians(args.gaze_deg[0]), math.radians(args.gaze_deg[1])


#: ``--thresholds``: the paper's mode thresholds (0.08 / 0.125 dpt) or the display's own, derived
#: from its certified contrast study (:func:`gazelayer.evaluate.contrast.derived_thresholds`).
THRESHOLD_SOURCES = ("paper", "derived")


def add_mode_thresholds(parser: argparse.ArgumentParser, *, explicit: bool = True) -> None:
    """``--thresholds paper|derived`` and (``explicit``) ``--varifocal-below-dpt`` and
    ``--panel-aligned-below-dpt``: the planner's mode thresholds (Sec. 3.2; defaults the paper's
    Sec. 5.2 values), read by :func:`mode_thresholds`."""
    parser.add_argument(
        "--thresholds",
        choices=THRESHOLD_SOURCES,
        default="paper",
        help="mode thresholds: the paper's 0.08 / 0.125 dpt (default), or derived from this display's "
        "own certified contrast study at convergence (`gazelayer evaluate contrast`; the first use "
        "runs the quick study, cached in ~/.cache/gazelayer/contrast)",
    )
    if not explicit:
        return
    parser.add_argument(
        "--varifocal-below-dpt",
        type=float,
        default=0.08,
        metavar="DPT",
        help="view-volume half-width below which the mode is varifocal (default 0.08, Sec. 5.2; a "
        "display's own: `gazelayer evaluate contrast`'s thresholds_dpt at its budget)",
    )
    parser.add_argument(
        "--panel-aligned-below-dpt",
        type=float,
        default=0.125,
        metavar="DPT",
        help="half-width below which the mode is panel-aligned, at or above it layered (default 0.125, "
        "Sec. 5.2)",
    )


def mode_thresholds(args: argparse.Namespace, derive: Callable[[], Any] | None = None):
    """The :class:`gazelayer.focus.ModeThresholds` of :func:`add_mode_thresholds`' options; with
    ``--thresholds derived``, ``derive()`` (a command passes the display's derivation; refused
    with both ``derived`` and explicit values, and where the command cannot derive)."""
    from gazelayer.focus import ModeThresholds

    if getattr(args, "thresholds", "paper") == "derived":
        explicit = getattr(args, "varifocal_below_dpt", 0.08), getattr(args, "panel_aligned_below_dpt", 0.125)
        require(
            explicit == (0.08, 0.125),
            "--thresholds derived cannot be combined with explicit threshold values",
        )
        require(derive is not None, "--thresholds derived is not available for this command")
        return derive()
    with bad_input("--varifocal-below-dpt/--panel-aligned-below-dpt"):
        return ModeThresholds(
            getattr(args, "varifocal_below_dpt", 0.08), getattr(args, "panel_aligned_below_dpt", 0.125)
        )


def add_accuracy(parser: argparse.ArgumentParser, default: float = 1.0) -> None:
    """``--accuracy-deg DEG``: the eye tracker's accuracy (checked > 0 by :func:`accuracy_deg`)."""
    parser.add_argument(
        "--accuracy-deg",
        type=float,
        default=default,
        metavar="DEG",
        help=f"eye-tracker accuracy in degrees (default {default:g})",
    )


ACCURACY_DEG = (0.001, 45.0)
"""The tracker accuracies a command accepts (deg): 3.6 arcsec (far better than any tracker) to
45 deg (a gaze cone over the whole field)."""


def accuracy_deg(args: argparse.Namespace) -> float:
    """``--accuracy-deg``, checked: in :data:`ACCURACY_DEG`."""
    a = args.accuracy_deg
    lo, hi = ACCURACY_DEG
    require(math.isfinite(a) and lo <= a <= hi, f"--accuracy-deg must lie in [{lo:g}, {hi:g}] deg, got {a:g}")
    return a


MAX_ITERATIONS = 10_000
"""The most NTF iterations a command runs per decomposition (``--max-iterations``, ``--iterations``)."""


def int_in(value: int, what: str, low: int, high: int) -> int:
    """An integer option in ``[low, high]`` (the message names the option and the range)."""
    require(low <= value <= high, f"{what} must lie in {low}..{high}, got {value}")
    return value


def seed(value: int, what: str = "--seed") -> int:
    """A random seed: ``0 <= seed < 2**32`` (what NumPy and torch generators accept alike)."""
    return int_in(value, what, 0, 2**32 - 1)


def focus_dpt(value: float | None, what: str) -> float | None:
    """A focus distance of the eye (dpt), checked: within the eye's accommodation range
    (:data:`gazelayer.cost.ACCOMMODATION_DPT`); ``None`` stays ``None``."""
    from gazelayer.cost import ACCOMMODATION_DPT

    if value is None:
        return None
    lo, hi = ACCOMMODATION_DPT
    require(
        math.isfinite(value) and lo <= value <= hi,
        f"{what} must lie in [{lo:g}, {hi:g}] dpt (the eye accommodates from infinity to about 10 cm), "
        f"got {value:g}",
    )
    return value


def add_vergence(parser: argparse.ArgumentParser) -> None:
    """``--vergence-dpt DPT``: the measured vergence distance (checked by :func:`vergence_dpt`)."""
    parser.add_argument(
        "--vergence-dpt",
        type=float,
        default=None,
        metavar="DPT",
        help="measured vergence distance in dpt (default: unknown, the gaze set W alone)",
    )


def vergence_dpt(value: float | None, what: str = "--vergence-dpt") -> float | None:
    """A measured vergence (dpt): ``None`` (unknown) or in ``[0, MAX_SCENE_DPT]``."""
    from gazelayer.cost import MAX_SCENE_DPT

    if value is None:
        return None
    require(
        math.isfinite(value) and 0 <= value <= MAX_SCENE_DPT,
        f"{what} must lie in [0, {MAX_SCENE_DPT:g}] dpt (0 = infinity, {MAX_SCENE_DPT:g} = "
        f"{100 / MAX_SCENE_DPT:g} cm), got {value:g}",
    )
    return value


def _architecture(text: str) -> str:
    name = _RENAMED_ARCHITECTURES.get(text, text)
    if name != text:
        deprecated(f"the architecture name {text!r}", repr(name))
    if name not in ARCHITECTURE_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown architecture {text!r}; choose from {', '.join(ARCHITECTURE_NAMES)}"
        )
    return name


def add_architectures(parser: argparse.ArgumentParser, *, default: list[str], help: str) -> None:
    """``--compare NAME ...``: architecture names of :class:`gazelayer.displays.DisplayKind`."""
    parser.add_argument(
        "--compare",
        nargs="+",
        type=_architecture,
        default=default,
        metavar="NAME",
        help=help + f" ({', '.join(ARCHITECTURE_NAMES)}; default: {' '.join(default)})",
    )


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask; at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def capped_workers(n: int | None, what: str = "--workers") -> int | None:
    """A count of worker processes or threads: at least 1, and at most :func:`available_cpus`
    (more would only share the same cores, each with its own memory: ``--workers 1000000000``
    started a thousand processes), capped with a warning on standard error."""
    if n is None:
        return None
    require(n >= 1, f"{what} must be >= 1, got {n}")
    cpus = available_cpus()
    if n > cpus:
        print(
            f"gazelayer: warning: {what} {n} is more than the {cpus} CPU(s) here; using {cpus}",
            file=sys.stderr,
        )
        return cpus
    return n


def check_device(name: str, what: str = "--device") -> None:
    """A torch device name (``cpu``, ``cuda``, ``cuda:1``) that exists here."""
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        raise InputError(f"{what} must be a torch device such as cpu or cuda, got {name!r}") from None
    require(device.type in ("cpu", "cuda"), f"{what} must be cpu or cuda, got {name!r}")
    require(device.type != "cuda" or torch.cuda.is_available(), f"{what} {name}: no CUDA device here")


def check_scheduler(address: str | None, timeout_s: float = 5.0) -> None:
    """``--scheduler tcp://HOST:PORT``: a Dask scheduler that answers, checked before any work (a
    TCP connection within ``timeout_s``; Dask itself would wait 30 s and then fail mid-study)."""
    if address is None:
        return
    import urllib.parse

    parsed = urllib.parse.urlsplit(address)
    try:
        host, port = parsed.hostname, parsed.port
    except ValueError:
        host = port = None
    require(
        parsed.scheme in ("tcp", "tls") and host and port,
        f"--scheduler must be an address tcp://HOST:PORT, got {address!r}",
    )
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise InputError(
            f"--scheduler {address}: no Dask scheduler answers there ({os_error(exc)}); start one "
            "with `dask scheduler` or leave --scheduler out"
        ) from None


# ----------------------------------------------------------------------------------------------
# outputs


def add_json(parser: argparse.ArgumentParser, what: str = "the results") -> None:
    """``--json FILE``: write ``what`` as JSON to FILE, ``-`` for standard output."""
    _group(parser, OUTPUT).add_argument(
        "--json",
        nargs="?",
        const=_BARE,
        default=None,
        action=_Json,
        metavar="FILE",
        help=f"write {what} as JSON to FILE ('-': standard output, the text report then goes to standard error)",
    )


def json_target(args: argparse.Namespace) -> str | None:
    """The ``--json`` value: a file name, :data:`STDOUT`, or ``None``."""
    return args.json


def report_stream(args: argparse.Namespace):
    """Where the human-readable report goes: standard error when the JSON goes to standard output."""
    return sys.stderr if json_target(args) == STDOUT else sys.stdout


def _existing_ancestor(path: pathlib.Path) -> pathlib.Path:
    """The nearest folder above ``path`` (or ``path`` itself) that exists."""
    p = path.absolute()
    while not (p.exists() or p.is_symlink()) and p != p.parent:
        p = p.parent
    return p


def _check_folder(folder: pathlib.Path, what: str) -> None:
    """``folder`` exists and can be written, or can be created: its nearest existing ancestor is a
    folder a file can be created in."""
    base = _existing_ancestor(folder)
    require(base.is_dir(), f"{what}: {str(base)!r} is a file, not a folder")
    try:
        atomic.probe_folder(base)
    except OSError as exc:
        raise InputError(
            f"{what}: cannot write into the folder {str(base)!r}: {exc.strerror or exc}"
        ) from None


def check_output_file(value: str | os.PathLike, what: str) -> pathlib.Path:
    """Check, before any work, that the program can write the file ``value`` later: not a folder,
    in a folder that exists and is writable or can be created; an existing device (``/dev/null``)
    must be writable. Creates nothing."""
    require(str(value) != "", f"{what}: empty file name")
    path = pathlib.Path(value)
    require(not path.is_dir(), f"{what}: {str(path)!r} is a folder, not a file")
    if atomic.is_special(path):
        require(os.access(path, os.W_OK), f"{what}: {str(path)!r} cannot be written")
        return path
    _check_folder(path.parent, what)
    return path


def check_output_folder(value: str | os.PathLike, what: str) -> pathlib.Path:
    """Check, before any work, that files can be written into the folder ``value`` (existing, or
    to be created). Creates nothing."""
    require(str(value) != "", f"{what}: empty folder name")
    path = pathlib.Path(value)
    require(not (path.exists() and not path.is_dir()), f"{what}: {str(path)!r} exists and is not a folder")
    _check_folder(path, what)
    return path


def check_outputs(args: argparse.Namespace) -> None:
    """Check the shared outputs a command was given -- ``--json FILE``, ``--plot PNG``, ``--out
    DIR`` -- before it does any work (:func:`check_output_file`, :func:`check_output_folder`)."""
    target = getattr(args, "json", None)
    if isinstance(target, (str, os.PathLike)) and target != STDOUT:
        check_output_file(target, "--json")
    if getattr(args, "plot", None) is not None:
        check_output_file(args.plot, "--plot")
    if getattr(args, "out", None) is not None:
        check_output_folder(args.out, "--out")


def output_path(value: str | os.PathLike, what: str) -> pathlib.Path:
    """A file the program is about to write, checked (:func:`check_output_file`); its folder is
    created.

    The one place that validates output paths (``--json``, ``--plot``, ``--video``, ...)."""
    path = check_output_file(value, what)
    with bad_input(what):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot create the folder {str(path.parent)!r}: {exc.strerror}") from None
    return path


def write_text(path: pathlib.Path, text: str, what: str | None = None) -> None:
    """Write ``text`` to ``path`` atomically (:func:`gazelayer.atomic.write_text`: a temporary
    file in the same folder, then renamed). An ``OSError`` (a full disk, a vanished folder) is
    the output's fault, named by ``what`` (default: the path)."""
    try:
        atomic.write_text(path, text)
    except OSError as exc:
        raise InputError(f"{what or str(path)}: cannot write {str(path)!r}: {exc.strerror or exc}") from exc


def finite_json(data: Any) -> Any:
    """``data`` with every non-finite float (NaN, +-inf: not JSON) replaced by ``None`` (``null``),
    recursively through dicts, lists and tuples."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_json(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_json(v) for v in data]
    return data


def write_json(target: str | None, data: Any, what: str = "--json") -> None:
    """Write ``data`` as JSON to ``target`` (a file, :data:`STDOUT`, or ``None``: nothing).

    Non-finite numbers are written as ``null`` (:func:`finite_json`): the output is strict JSON.
    """
    if target is None:
        return
    text = json.dumps(finite_json(data), indent=2, allow_nan=False) + "\n"
    if target == STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    write_text(output_path(target, what), text, what)


def add_plot(parser: argparse.ArgumentParser, what: str) -> None:
    """``--plot PNG``: write ``what`` as a PNG (checked by :func:`output_path`)."""
    _group(parser, OUTPUT).add_argument("--plot", metavar="PNG", default=None, help=f"write {what} as a PNG")


def add_out(
    parser: argparse.ArgumentParser, *, default: str | None = None, required: bool = False, what: str
) -> None:
    """``--out DIR``: the folder ``what`` is written into (created)."""
    if default is not None:
        when = f"default ./{default}"
    else:
        when = "required" if required else "default: none written"
    _group(parser, OUTPUT).add_argument(
        "--out",
        metavar="DIR",
        default=default,
        required=required,
        help=f"folder for {what}, created ({when})",
    )


def out_dir(value: str | os.PathLike | None, what: str = "--out") -> pathlib.Path | None:
    """The ``--out`` folder, checked (:func:`check_output_folder`) and created; ``None`` stays ``None``."""
    if value is None:
        return None
    path = check_output_folder(value, what)
    with bad_input(what):
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot create the folder {str(path)!r}: {exc.strerror}") from None
    return path
