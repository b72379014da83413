"""The accurate eye against the physics and the fast Eq. 1 model (issue 13): the figures of the README.

* ``mtf``: relative contrast of a vertical cosine grating seen through one layer (front transparent,
  or the mirror case: the grating on the front grid, back transparent) and rendered as a plane
  (``render.dof_image``), against the disc's ``2 J1(x) / x``, for circles of confusion in that
  layer's pixels; Eq. 1's grid beside it.
* ``cells``: two patterned, blurred layers (uniform noise and smooth patterns, float64): PSNR of
  the accurate eye with ``n`` cells per side, of its default, and of Eq. 1's grid, against 48 cells
  per side.
* ``relative``: the frame that moves with one layer against the present frame, out of the web
  viewer's view volume: each frame's default against its own limit, the limits' agreement, and
  the time of one perceive at 256 px.
* ``mismatch``: patterns fitted by NTF with Eq. 1's grid, with the accurate eye at its fitting cell
  size (``decompose.FIT_CELL_PX``) and at the judging eye's (``layers.CELL_PX``), judged by the
  accurate eye: PSNR averaged over 7 focus distances across the volume against the ground truth,
  on the built-in scenes, and the CPU seconds of each fit.

    OMP_NUM_THREADS=1 python benchmarks/eye_accuracy.py mtf
    OMP_NUM_THREADS=1 python benchmarks/eye_accuracy.py cells
    OMP_NUM_THREADS=1 python benchmarks/eye_accuracy.py relative
    OMP_NUM_THREADS=1 python benchmarks/eye_accuracy.py mismatch --sizes 64 128
"""

from __future__ import annotations

import argparse
import math
import time

import torch
import torch.nn.functional as F

from gazelayer import decompose, layers, optics, render, scene
from gazelayer.layers import PupilSampling
from gazelayer.scene import Scene

PITCH = optics.prototype().back.pitch_rad
PUPIL = 4e-3


def fundamental(img: torch.Tensor, rho: float, margin: int = 24) -> float:
    """Amplitude of the cosine of ``rho`` cycles/px along x (least squares, edges left out)."""
    row = img.double().reshape(-1, *img.shape[-2:])[:, margin:-margin, margin:-margin].mean((0, 1))
    x = torch.arange(margin, img.shape[-1] - margin, dtype=torch.float64)
    basis = torch.stack(
        [torch.ones_like(x), torch.cos(2 * math.pi * rho * x), torch.sin(2 * math.pi * rho * x)], 1
    )
    c = torch.linalg.lstsq(basis, row[:, None]).solution[:, 0]
    return float(torch.hypot(c[1], c[2]))


def grating(h: int, w: int, rho: float) -> torch.Tensor:
    x = torch.arange(w, dtype=torch.float64)
    return (0.5 + 0.4 * torch.cos(2 * math.pi * rho * x)).float().expand(1, h, w).contiguous()


def mtf(rhos, cocs, n: int = 128) -> None:
    fov = n * PITCH
    d_front, d_back = 3.0, 0.5
    for rho in rhos:
        rows = {k: [] for k in ("analytic", "disc_blur", "dof_image", "perceive back", "perceive front")}
        rows.update({"EQ1 back": [], "EQ1 front": []})
        gb, gf = grating(n, n, rho), grating(n // 2, n // 2, rho)
        ones_f, ones_b = torch.ones(1, n // 2, n // 2), torch.ones(1, n, n)

        def seen(front, back, focus, sampling, rho_retina):
            return fundamental(
                layers.perceive(
                    front, back, layers.LayerGeometry(d_front, d_back, fov), focus, sampling=sampling
                ),
                rho_retina,
            )

        for c in cocs:
            rows["analytic"].append(optics.disc_mtf(rho, c))
            rows["disc_blur"].append(fundamental(render.disc_blur(gb, c), rho) / 0.4)
            plane = Scene(gb.expand(3, n, n).contiguous(), torch.full((n, n), d_back), fov, "grating")
            rows["dof_image"].append(
                fundamental(render.dof_image(plane, d_back + c * PITCH / PUPIL), rho) / 0.4
            )
            for sampling, name in ((PupilSampling.ACCURATE, "perceive"), (PupilSampling.EQ1, "EQ1")):
                focus_b = d_back + c * PITCH / PUPIL
                rows[f"{name} back"].append(
                    seen(ones_f, gb, focus_b, sampling, rho) / seen(ones_f, gb, d_back, sampling, rho)
                )
                focus_f = d_front - c * 2 * PITCH / PUPIL  # c in front pixels
                rows[f"{name} front"].append(
                    seen(gf, ones_b, focus_f, sampling, rho / 2)
                    / seen(gf, ones_b, d_front, sampling, rho / 2)
                )
        print(f"rho = {rho} cycles/px | c (px): " + " ".join(f"{c:6.2f}" for c in cocs))
        for k, v in rows.items():
            print(f"  {k:15s} " + " ".join(f"{x:6.3f}" for x in v))


def _smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    k = torch.exp(-(torch.arange(-6, 7, dtype=torch.float64) ** 2) / (2 * sigma * sigma))
    k = k / k.sum()
    x = F.conv2d(F.pad(x[:, None], (6, 6, 0, 0), mode="replicate"), k[None, None, None, :])
    x = F.conv2d(F.pad(x, (0, 0, 6, 6), mode="replicate"), k[None, None, :, None])[:, 0]
    return (x - x.min()) / (x.max() - x.min())


def _psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    return -10 * math.log10(float(((a.double() - b.double()) ** 2).mean()) + 1e-30)


def cells(n: int = 64) -> None:
    fov = n * PITCH
    g = torch.Generator().manual_seed(0)
    noise = (
        torch.rand(3, n // 2, n // 2, generator=g, dtype=torch.float64),
        torch.rand(3, n, n, generator=g, dtype=torch.float64),
    )
    smooth = (
        _smooth(torch.rand(3, n // 2, n // 2, generator=g, dtype=torch.float64), 1.0),
        _smooth(torch.rand(3, n, n, generator=g, dtype=torch.float64), 2.0),
    )
    for d1, d2, focus in ((1.3, 1.0, 1.15), (1.5, 0.9, 1.2), (5.0, 0.8, 2.0)):
        geo = layers.LayerGeometry(d1, d2, fov)
        side = layers.StackModel.create(geo, (n // 2, n // 2), (n, n), [focus]).sides[0]
        cb, cf = optics.coc_px(d2, focus, PITCH), optics.coc_px(d1, focus, 2 * PITCH)
        for name, (front, back) in (("noise", noise), ("smooth", smooth)):
            ref = layers.perceive(front, back, layers.LayerGeometry(d1, d2, fov), focus, n_side=48)
            row = [f"{d1}/{d2} dpt at {focus} (CoC {cb:.2f} back px, {cf:.2f} front px), {name}:"]
            row += [
                f"n={k} {_psnr(layers.perceive(front, back, layers.LayerGeometry(d1, d2, fov), focus, n_side=k), ref):.1f}"
                for k in (1, 2, 4, 8)
            ]
            row.append(
                f"default n={side} {_psnr(layers.perceive(front, back, layers.LayerGeometry(d1, d2, fov), focus), ref):.1f}"
            )
            eq1 = layers.perceive(
                front.float(),
                back.float(),
                layers.LayerGeometry(d1, d2, fov),
                focus,
                sampling=PupilSampling.EQ1,
            )
            row.append(f"EQ1 {_psnr(eq1, ref):.1f} dB")
            print(" | ".join(row))


def _band_limited(shape, generator, band_cpp: float = 0.28) -> torch.Tensor:
    """Noise with every frequency below ``band_cpp`` (cycles/px along each axis), mean 0.5."""
    x = torch.rand(*shape, generator=generator, dtype=torch.float64)
    fy = torch.fft.fftfreq(shape[-2], dtype=torch.float64)[:, None].abs()
    fx = torch.fft.fftfreq(shape[-1], dtype=torch.float64)[None].abs()
    y = torch.fft.ifft2(torch.fft.fft2(x) * ((fy < band_cpp) & (fx < band_cpp))).real
    return 0.5 + 0.1 * y / y.std()


def _present(model: layers.StackModel, front, back, n_side=None) -> torch.Tensor:
    """``model``'s slice 0 with every slice in the present frame (its rule's cells, or ``n_side``)."""
    if n_side is None:
        n_side = layers.accurate.present_frame_side(
            model.geometry, model.front_hw, model.back_hw, model.focus_dpt[0]
        )
    m = layers.StackModel.create(
        model.geometry,
        model.front_hw,
        model.back_hw,
        model.focus_dpt,
        n_side=n_side,
        dtype=model.offsets_m[0].dtype,
    )
    return layers.accurate.AccurateSampler.for_model(m, relative_frame=False).perceive(front, back)[0], n_side


def relative(n: int = 128, timing_px: int = 256, focus=(0.0, 0.9, 2.5, 3.5, 4.8)) -> None:
    """The frame that moves with one layer (``gazelayer.layers.relative``) against the present
    frame, out of the view volume of the web viewer's layers (1.57 / 1.40 dpt): PSNR of each
    frame's default against its own limit (24 cells per side relative, 40 present), the two limits'
    agreement, and ms per perceive at ``timing_px`` (one thread, min of 5, float32)."""
    import time

    fov = n * PITCH
    geo = layers.LayerGeometry(1.57, 1.40, fov)
    g = torch.Generator().manual_seed(0)
    patterns = {
        "band-limited noise": (_band_limited((3, n // 2, n // 2), g), _band_limited((3, n, n), g)),
        "smooth": (
            _smooth(torch.rand(3, n // 2, n // 2, generator=g, dtype=torch.float64), 1.0),
            _smooth(torch.rand(3, n, n, generator=g, dtype=torch.float64), 2.0),
        ),
        "uniform noise": (
            torch.rand(3, n // 2, n // 2, generator=g, dtype=torch.float64),
            torch.rand(3, n, n, generator=g, dtype=torch.float64),
        ),
    }
    big = layers.LayerGeometry(1.57, 1.40, timing_px * PITCH)
    fb = (torch.rand(3, timing_px // 2, timing_px // 2), torch.rand(3, timing_px, timing_px))

    def best_ms(f) -> float:
        f()
        times = []
        for _ in range(5):
            t = time.perf_counter()
            f()
            times.append(time.perf_counter() - t)
        return 1e3 * min(times)

    for f in focus:
        model = layers.StackModel.create(geo, (n // 2, n // 2), (n, n), [f], dtype=torch.float64)
        rel = model.sampler.slices[0].relative
        frame = (
            f"relative (reference {'front' if rel.ref == 0 else 'back'})" if rel is not None else "present"
        )
        fine = layers.StackModel.create(geo, (n // 2, n // 2), (n, n), [f], n_side=24, dtype=torch.float64)
        timed = layers.StackModel.create(big, (timing_px // 2,) * 2, (timing_px,) * 2, [f])
        side = layers.accurate.present_frame_side(big, timed.front_hw, timed.back_hw, f)
        present_model = layers.StackModel.create(big, timed.front_hw, timed.back_hw, [f], n_side=side)
        present_sampler = layers.accurate.AccurateSampler.for_model(present_model, relative_frame=False)
        ms = best_ms(lambda: timed.perceive(*fb)), best_ms(lambda: present_sampler.perceive(*fb))
        print(
            f"focus {f} dpt: {frame}, {model.sides[0]} cells per side; at {timing_px} px "
            f"{timed.sides[0]} vs {side} per side, {ms[0]:.1f} vs {ms[1]:.1f} ms (x{ms[1] / ms[0]:.2f})"
        )
        for name, (front, back) in patterns.items():
            ours = model.perceive(front, back)[0]
            limit_rel = fine.perceive(front, back)[0] if rel is not None else None
            present, p_side = _present(model, front, back)
            limit_present, _ = _present(model, front, back, 40)
            row = f"  {name}: present n={p_side} {_psnr(present, limit_present):.1f} dB"
            if limit_rel is not None:
                row += f" | relative n={model.sides[0]} {_psnr(ours, limit_rel):.1f} dB"
                row += f" | limits agree to {_psnr(limit_rel, limit_present):.1f} dB"
            print(row, flush=True)


def mismatch(sizes, half_widths, iterations: int = 30) -> None:
    variants = (
        ("Eq. 1", PupilSampling.EQ1, decompose.FIT_CELL_PX),
        ("accurate", PupilSampling.ACCURATE, decompose.FIT_CELL_PX),
        ("accurate, judging cells", PupilSampling.ACCURATE, layers.CELL_PX),
    )
    for n in sizes:
        fov = optics.prototype().window(n).fov_rad
        for name in ("hall", "shelf", "candle"):
            sc = scene.builtin(name, n)
            q = slice(n // 2 - n // 8, n // 2 + n // 8)
            centre = float(sc.depth_dpt[q, q].median())
            for hw in half_widths:
                near, far = centre + hw, max(0.0, centre - hw)
                depths = render.stack_depths(near, far, 0.1)
                stack = render.focal_stack(sc, depths)
                weights = torch.full((len(depths),), 1 / len(depths), dtype=torch.float64)
                ev = torch.linspace(far, near, 7)
                truth = render.focal_stack(sc, ev)
                row = [f"{name} {n} px, {near:.2f}-{far:.2f} dpt ({len(depths)} slices):"]
                for label, sampling, cell_px in variants:
                    t = time.process_time()
                    res = decompose.ntf(stack, depths, weights, layers.LayerGeometry(near, far, fov), n // 2, decompose.NTFSettings(iterations, 0.0, relaxation=1.0, momentum=False, line_search=False, sampling=sampling, cell_px=cell_px))  # fmt: skip
                    cpu = time.process_time() - t
                    seen = layers.perceive_stack(
                        res.front, res.back, layers.LayerGeometry(near, far, fov), ev
                    ).clamp(0, 1)
                    psnr = sum(_psnr(seen[i], truth[i]) for i in range(len(ev))) / len(ev)
                    row.append(f"{label} {psnr:.2f} dB ({cpu:.1f} s)")
                print(" | ".join(row), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    m = sub.add_parser("mtf")
    m.add_argument("--rho", type=float, nargs="+", default=[0.31, 0.19])
    m.add_argument("--coc", type=float, nargs="+", default=[0.0, 0.1, 0.4, 0.5, 0.55, 0.9, 1.2, 2.0, 3.0])
    sub.add_parser("cells")
    sub.add_parser("relative")
    mm = sub.add_parser("mismatch")
    mm.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    mm.add_argument("--half-widths", type=float, nargs="+", default=[0.15, 0.3])
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.what == "mtf":
        mtf(args.rho, args.coc)
    elif args.what == "cells":
        cells()
    elif args.what == "relative":
        relative()
    else:
        mismatch(args.sizes, args.half_widths)


if __name__ == "__main__":
    main()
