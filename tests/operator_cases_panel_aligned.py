"""Linear operators of the panel-aligned log-domain system (paper Sec. 3.5, Eq. 5-6)."""

from gazelayer.layers import LayerGeometry
from gazelayer.panel_aligned import (
    AreaDownsample,
    AreaUpsample,
    Boundary,
    DiscBlur,
    panel_aligned_system,
)

_FOV = 5.575e-4  # the prototype's back pitch in rad per pixel


def _system(back_px: int, front_px: int, boundary: Boundary):
    return panel_aligned_system(
        (2, back_px, back_px), LayerGeometry(1.0, 0.2, back_px * _FOV), front_px, boundary=boundary
    )


CASES = {
    "disc_blur_circular": lambda: DiscBlur((2, 12, 10), 3.3, Boundary.CIRCULAR),
    "disc_blur_symmetric": lambda: DiscBlur((2, 12, 10), 3.3, Boundary.SYMMETRIC),
    "disc_blur_identity": lambda: DiscBlur((1, 5, 5), 0.0, Boundary.SYMMETRIC),
    "area_upsample_x2": lambda: AreaUpsample((2, 6, 5), (2, 12, 10)),
    "area_upsample_non_integer": lambda: AreaUpsample((2, 7, 4), (2, 12, 10)),
    "area_downsample_non_integer": lambda: AreaDownsample((2, 7, 4), (2, 12, 10)),
    "c_front_back_symmetric": lambda: _system(16, 8, Boundary.SYMMETRIC).a,
    "c_back_front_symmetric": lambda: _system(16, 8, Boundary.SYMMETRIC).b,
    "c_back_front_circular_odd": lambda: _system(15, 8, Boundary.CIRCULAR).b,
}
