"""RGB-D scenes: the input of the focal-stack renderer (paper Sec. 3.3; docs/design.md, "Conventions").

A :class:`Scene` is a colour image ``(3, H, W)`` (float32, linear intensity in [0, 1]) with a depth
map ``(H, W)`` in diopters (0 = infinity, larger = nearer) over a field of ``fov_rad`` radians
across its width (square pixels, pitch ``fov_rad / W``).

The package follows its three seams:

* :mod:`.core` -- the :class:`Scene` and the sRGB transfer functions;
* :mod:`.raycast` -- a small analytic ray caster (planes, boxes with a yaw, spheres, vertical
  cylinders, textured with scikit-image's bundled sample images), deterministic at any resolution;
* :mod:`.builtins` -- the scenes by name (:func:`names`, :func:`named`): :func:`builtin`, three
  procedural scenes of high depth complexity like the paper's (a) ``"hall"``, (b) ``"shelf"``,
  (c) ``"candle"`` -- the world is fixed, the field is a window of it: at the default field (the
  prototype's angular pitch) a 256-pixel scene is the centre crop of the 1440-pixel one -- and
  :func:`middlebury`, the real Middlebury 2014 *Motorcycle* scene bundled with scikit-image,
  converted to metric depth with its calibration;
* :mod:`.files` -- the user's own colour and depth files (:func:`load_rgbd`, :func:`load_depth`).

Every public name is importable from ``gazelayer.scene``.
"""

from gazelayer.scene.builtins import (
    MIDDLEBURY,
    MIDDLEBURY_BASELINE_MM,
    MIDDLEBURY_DOFFS_PX,
    MIDDLEBURY_FOCAL_PX,
    MIDDLEBURY_SCALE,
    builtin,
    builtin_names,
    middlebury,
    named,
    names,
)
from gazelayer.scene.core import Scene, linear_to_srgb, prototype_fov_rad, srgb_to_linear
from gazelayer.scene.files import (
    ACCEPTED_DEPTH,
    MAX_IMAGE_PX,
    DepthFile,
    DepthUnit,
    load_depth,
    load_rgbd,
    read_depth,
    read_rgbd,
)

__all__ = [
    "Scene",
    "DepthUnit",
    "builtin_names",
    "builtin",
    "middlebury",
    "names",
    "named",
    "load_rgbd",
    "load_depth",
    "read_rgbd",
    "read_depth",
    "DepthFile",
    "ACCEPTED_DEPTH",
    "MAX_IMAGE_PX",
    "srgb_to_linear",
    "linear_to_srgb",
    "prototype_fov_rad",
    "MIDDLEBURY",
    "MIDDLEBURY_SCALE",
    "MIDDLEBURY_FOCAL_PX",
    "MIDDLEBURY_BASELINE_MM",
    "MIDDLEBURY_DOFFS_PX",
]
