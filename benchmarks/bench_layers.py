"""Speed of the two-layer forward model (Eq. 2) and of one NTF iteration (Eq. 4).

For each back-panel size (front at half the resolution, both at the prototype's angular pitch, so
that the pupil views per slice do not depend on the size) it prints the median ms of

* ``perceive``: one :func:`gazelayer.layers.perceive` call at the volume's centre by the accurate
  eye (the default) and by Eq. 1's grid (``PupilSampling.EQ1``), and the baseline: Eq. 1's image
  by a per-view Python loop of ``grid_sample`` calls (one view at a time, the obvious
  implementation) in the same process, with its difference from the EQ1 model;
* ``NTF iteration``: one iteration of :func:`gazelayer.decompose.ntf` (front and back updates and
  the objective) on a focal stack over the volume, 0.1 dpt apart, with either eye, and its ratio
  to the stacked forward model (:func:`gazelayer.layers.perceive_stack`) of the same stack;

with the views of each slice and the slice count. Geometry: layers at 1.3 and
1.0 dpt (a 0.3 dpt volume, four slices), pupil 4 mm.

    python benchmarks/bench_layers.py                 # 256 and 1440 px back on the CPU
    python benchmarks/bench_layers.py --sizes 256 720 1440 --device cuda
"""

from __future__ import annotations

import argparse
import dataclasses

import torch
import torch.nn.functional as F

from gazelayer import decompose, layers, optics, render
from gazelayer.timing import time_ms

FRONT_DPT, BACK_DPT = 1.3, 1.0


def median_ms(fn, repeats: int, device) -> float:
    """Median ms of ``fn()`` after one warm-up run (:func:`gazelayer.timing.time_ms`)."""
    return time_ms(fn, device, repeats=repeats)


def loop_perceive(front, back, focus_dpt, fov_rad, pupil_m=4e-3):
    """Baseline: Eq. 2 with one ``grid_sample`` per pupil view and layer."""
    c, h, w = back.shape
    side = layers.view_side(
        front.shape[1:],
        back.shape[1:],
        layers.LayerGeometry(FRONT_DPT, BACK_DPT, fov_rad, optics.EyeModel(pupil_m=pupil_m)),
        focus_dpt,
    )
    views = optics.pupil_offsets_m(side, pupil_m, device=back.device)
    gx = (2 * torch.arange(w, device=back.device) + 1.0) / w - 1
    gy = (2 * torch.arange(h, device=back.device) + 1.0) / h - 1
    base = torch.stack(torch.meshgrid(gx, gy, indexing="xy"), -1)[None]
    out = torch.zeros_like(back)
    for u in views:

        def shift(d, u=u):
            return base + 2 * u * (d - focus_dpt) / torch.tensor([fov_rad, fov_rad * h / w], device=u.device)

        s1 = F.grid_sample(front[None], shift(FRONT_DPT), align_corners=False, padding_mode="border")
        s2 = F.grid_sample(back[None], shift(BACK_DPT), align_corners=False, padding_mode="border")
        out += (s1 * s2)[0]
    return out / len(views)


def bench(size: int, device, repeats: int) -> None:
    display = optics.prototype().window(size)
    fov = display.fov_rad
    g = torch.Generator().manual_seed(0)
    front = torch.rand(3, display.front.n_px, display.front.n_px, generator=g).to(device)
    back = torch.rand(3, size, size, generator=g).to(device)
    centre = (FRONT_DPT + BACK_DPT) / 2
    stack_dpt = render.stack_depths(FRONT_DPT, BACK_DPT, 0.1)
    geometry = layers.LayerGeometry(FRONT_DPT, BACK_DPT, fov)
    target = layers.perceive_stack(
        front, back, layers.LayerGeometry(FRONT_DPT, BACK_DPT, fov), stack_dpt
    ).clamp(0, 1)
    weights = torch.full((len(stack_dpt),), 1.0 / len(stack_dpt))
    base = median_ms(lambda: loop_perceive(front, back, centre, fov), repeats, device)
    for sampling in layers.PupilSampling:
        name = sampling.name.lower()
        model = layers.StackModel.create(
            geometry, front.shape[1:], back.shape[1:], stack_dpt, sampling=sampling, device=device
        )
        centre_views = layers.StackModel.create(
            geometry, front.shape[1:], back.shape[1:], [centre], sampling=sampling
        ).n_views[0]

        def seen(sampling=sampling):
            return layers.perceive(
                front, back, layers.LayerGeometry(FRONT_DPT, BACK_DPT, fov), centre, sampling=sampling
            )

        ours = median_ms(seen, repeats, device)
        diff = float((seen(layers.PupilSampling.EQ1) - loop_perceive(front, back, centre, fov)).abs().max())
        print(
            f"{size:>5}/{display.front.n_px:<5} perceive {name:8} {ours:8.1f} ms   per-view loop {base:9.1f} ms   "
            f"x{base / ours:5.2f}   ({centre_views} views; the loop is Eq. 1's, max |diff| from EQ1 {diff:.1e})"
        )
        stack_ms = median_ms(lambda model=model: model.perceive(front, back), repeats, device)

        def run(iterations, sampling=sampling):
            return decompose.ntf(
                target,
                stack_dpt,
                weights,
                layers.LayerGeometry(FRONT_DPT, BACK_DPT, fov),
                display.front.n_px,
                dataclasses.replace(decompose.NTFSettings.paper(iterations, 0.0), sampling=sampling),
            )

        per_it = median_ms(lambda: run(1), repeats, device) - median_ms(lambda: run(0), repeats, device)
        fit = layers.StackModel.create(
            geometry,
            front.shape[1:],
            back.shape[1:],
            stack_dpt,
            sampling=sampling,
            cell_px=decompose.FIT_CELL_PX,
        )
        print(
            f"{'':>11} NTF iter {name:8} {per_it:8.1f} ms   perceive_stack {stack_ms:8.1f} ms   "
            f"x{per_it / stack_ms:5.2f}   ({len(stack_dpt)} slices, views {list(model.n_views)}, "
            f"fitted with {list(fit.n_views)})"
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[256, 1440], help="back-panel pixels across")
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print(f"device {args.device}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    print(f"{'back/front':>11} {'':14}{'median':>10}")
    for size in args.sizes:
        bench(size, args.device, args.repeats if size <= 720 else 1)


if __name__ == "__main__":
    main()
