"""Could the accurate eye's cells run in the spatial domain? (issue 28, item 2: accurate <= 3x Eq. 1)

The accurate eye (:mod:`gazelayer.layers.accurate`) applies each slice's ``V + 1`` filters per layer
(the cells' separable shift-and-box factors minus the disc, and the disc) as transfer functions:
one inverse transform per filter and channel. Here the *same* filters are applied as spatial
kernels instead: each transfer function's kernel (its inverse transform) truncated to offsets
``-R .. R`` (``--normalise``: rescaled to keep its value at zero frequency), the cells' as two 1-D
passes (they are separable), the disc as one 2-D pass (``--disc-rank K``: K separable ones), on
the replicate-padded layers, once by ``torch.nn.functional.conv2d`` and once by explicit taps
(``taps``), then the products of the form
``r = sum_v a_v d_v,1 d_v,2 + (2 - S) k_1 k_2``. So the only difference from the accurate eye is
the truncation; the script prints how far each ``R`` is from it (the interior, 16 px from the
edges: the two pad differently) and what it costs, beside the accurate eye and Eq. 1 on built
models: per R all four interleaved (:func:`gazelayer.timing.interleaved`, A, B, A, B), the
minimum CPU time of ``--repeats``, one thread::

    OMP_NUM_THREADS=1 python benchmarks/eye_spatial.py --normalise     # the bench's perceive case
    OMP_NUM_THREADS=1 python benchmarks/eye_spatial.py --layers 1.65 0.45 --focus 1.05
    OMP_NUM_THREADS=1 python benchmarks/eye_spatial.py --normalise --pattern noise

How far the cut is from the accurate eye depends on the layers' content: the cells' kernels (a
fractional shift and a box, exact in the Fourier domain) decay slowly, so smooth layers hide
what noise shows (``--pattern noise``).

A slice the accurate eye computes in the relative frame, or with a layer in focus, is refused
(this prototype covers the present frame with both layers blurred).
"""

from __future__ import annotations

import argparse
import math

import torch
import torch.nn.functional as F

from gazelayer import layers, optics
from gazelayer import scene as scenes
from gazelayer.heap import keep_temporaries_in_heap
from gazelayer.layers import accurate
from gazelayer.timing import interleaved

MARGIN_PX = 16


def _centred(k: torch.Tensor, r: int) -> torch.Tensor:
    """The offsets ``-r .. r`` of a kernel whose offset 0 is index 0 (circular), last dim."""
    return torch.cat([k[..., -r:], k[..., : r + 1]], -1)


def kernels(s, fft_hw, i: int, r: int, normalise: bool = False):
    """Layer ``i``'s truncated kernels of slice ``s``, flipped for ``conv2d``'s correlation:
    ``(ky (V, L), kx (V, L), disc (L, L))``, ``L = 2 r + 1``; with ``normalise`` each keeps its
    transfer function's value at zero frequency."""
    fh, fw = fft_hw
    ty, tx = s.factors[i]
    ky = _centred(torch.fft.ifft(ty, dim=-1).real, r)
    kx = _centred(torch.fft.irfft(tx, n=fw, dim=-1), r)
    kd = torch.fft.irfft2(s.disc[i].to(torch.complex128), s=(fh, fw))
    kd = _centred(_centred(kd, r).T, r).T
    if normalise:
        ky = ky * (ty[:, :1].real / ky.sum(-1, keepdim=True))
        kx = kx * (tx[:, :1].real / kx.sum(-1, keepdim=True))
        kd = kd / kd.sum()
    return ky.flip(-1).float(), kx.flip(-1).float(), kd.flip(0).flip(1).float()


def _views(x: torch.Tensor, ker, r: int):
    ky, kx, kd = ker
    xp = F.pad(x[:, None], (r, r, r, r), mode="replicate")
    rows = F.conv2d(xp, kx[:, None, None, :])
    cells = F.conv2d(rows, ky[:, None, :, None], groups=ky.shape[0])
    return cells, F.conv2d(xp, kd[None, None])[:, 0]


def _taps(x: torch.Tensor, ker, r: int, disc_rank: int = 0):
    """:func:`_views` by explicit taps (one ``add_`` per kernel value), the cells' 1-D passes
    shared where cells share a factor (a 2 x 2 grid has two distinct factors per axis); with
    ``disc_rank`` the disc as that many separable kernels (its leading singular pairs)."""
    ky, kx, kd = ker
    c, h, w = x.shape
    n = 2 * r + 1
    xp = F.pad(x[None], (r, r, r, r), mode="replicate")[0]
    unique_x, which_x = torch.unique(kx, dim=0, return_inverse=True)
    rows = x.new_zeros((len(unique_x), c, h + 2 * r, w))
    for u, k in enumerate(unique_x.tolist()):
        for j in range(n):
            rows[u].add_(xp[:, :, j : j + w], alpha=k[j])
    cells = x.new_zeros((len(ky), c, h, w))
    for v, k in enumerate(ky.tolist()):
        src = rows[int(which_x[v])]
        for j in range(n):
            cells[v].add_(src[:, j : j + h, :], alpha=k[j])
    disc = x.new_zeros((c, h, w))
    if disc_rank:
        u, sv, vt = torch.linalg.svd(kd.double())
        tmp = x.new_empty((c, h + 2 * r, w))
        for q in range(disc_rank):
            kxq, kyq = (vt[q] * sv[q]).tolist(), u[:, q].tolist()
            tmp.zero_()
            for j in range(n):
                tmp.add_(xp[:, :, j : j + w], alpha=kxq[j])
            for j in range(n):
                disc.add_(tmp[:, j : j + h, :], alpha=kyq[j])
    else:
        for a, row in enumerate(kd.tolist()):
            for b, k in enumerate(row):
                disc.add_(xp[:, a : a + h, b : b + w], alpha=k)
    return cells, disc


def spatial_perceive(sampler, s, kers, front, back, r: int) -> torch.Tensor:
    """The slice's retinal image ``(C, H, W)`` with the truncated kernels ``kers`` (both layers),
    the views by ``conv2d`` (:func:`_views`)."""
    w = torch.tensor(s.weights, dtype=back.dtype)
    v = len(s.area)
    b1, k1 = _views(sampler._up(front), kers[0], r)
    b2, k2 = _views(back, kers[1], r)
    return ((b1 - k1[:, None]) * (b2 - k2[:, None]) * w[:v, None, None]).sum(1) + w[v] * (k1 * k2)


def tap_perceive(sampler, s, kers, front, back, r: int, disc_rank: int = 0) -> torch.Tensor:
    """:func:`spatial_perceive` with the views by explicit taps (:func:`_taps`) and the products
    accumulated in place."""
    weights = list(s.weights)
    v = len(s.area)
    b1, k1 = _taps(sampler._up(front), kers[0], r, disc_rank)
    b2, k2 = _taps(back, kers[1], r, disc_rank)
    b1 -= k1
    b2 -= k2
    out = torch.mul(k1, k2).mul_(weights[v])
    for j in range(v):
        out.addcmul_(b1[j], b2[j], value=weights[j])
    return out


def _psnr_of(diff: torch.Tensor) -> float:
    mse = float(diff.square().mean())
    return math.inf if mse == 0 else -10 * math.log10(mse)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--layers", type=float, nargs=2, default=(1.3, 1.0), metavar=("FRONT", "BACK"))
    p.add_argument("--focus", type=float, default=1.15)
    p.add_argument("--radii", type=int, nargs="+", default=[2, 3, 4, 6, 8])
    p.add_argument("--scene", default="shelf")
    p.add_argument(
        "--pattern",
        choices=("scene", "noise"),
        default="scene",
        help="the layers: the scene's colours (front mirrored, at its resolution) or seeded "
        "uniform noise in [0.2, 1] (the bench's patterns; what a decomposition's patterns are closer to)",
    )
    p.add_argument(
        "--repeats", type=int, default=9, help="interleaved rounds (the minimum CPU time is taken)"
    )
    p.add_argument("--normalise", action="store_true", help="truncated kernels keep their sum (DC)")
    p.add_argument(
        "--disc-rank", type=int, default=0, help="taps: the disc as this many separable kernels (0: 2-D)"
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    keep_temporaries_in_heap()
    n = args.size
    display = optics.prototype().window(n)
    sc = scenes.named(args.scene, n)
    geometry = layers.LayerGeometry(*args.layers, sc.fov_rad, display.eye)
    front_hw = tuple(display.front_hw((n, n)))
    if args.pattern == "noise":
        g = torch.Generator().manual_seed(7)
        front = 0.2 + 0.8 * torch.rand(3, *front_hw, generator=g)
        back = 0.2 + 0.8 * torch.rand(3, n, n, generator=g)
    else:
        back = sc.color.clone()
        front = F.interpolate(sc.color.flip(-1)[None], size=front_hw, mode="area")[0].clamp(0.05, 1.0)
    focus = torch.tensor([args.focus], dtype=torch.float64)
    model = layers.StackModel.create(geometry, front_hw, (n, n), focus)
    eq1 = layers.StackModel.create(geometry, front_hw, (n, n), focus, sampling=layers.PupilSampling.EQ1)
    sampler = accurate.AccurateSampler.for_model(model)
    s = sampler.slices[0]
    if s.relative is not None or s.area is None:
        raise SystemExit("this slice is not in the present frame with both layers blurred; see the docstring")
    ref = sampler.perceive(front, back)[0]
    m = MARGIN_PX
    print(
        f"{args.scene if args.pattern == 'scene' else 'noise'} {n} px, layers {args.layers[0]}/{args.layers[1]} dpt, focus {args.focus} dpt: "
        f"{len(s.area)} cells, Fourier grid {tuple(sampler.grid.fft_hw)}"
    )
    far = _psnr_of((eq1.perceive(front, back)[0] - ref)[:, m:-m, m:-m])
    print(f"Eq. 1 against the accurate eye: {far:.1f} dB")
    print(
        "R | accurate eye (transforms) | Eq. 1 | views by | CPU ms | x Eq. 1 | max |diff| | PSNR of the difference (dB)"
    )
    for r in args.radii:
        kers = tuple(kernels(s, sampler.grid.fft_hw, i, r, args.normalise) for i in range(2))
        runs = {
            "conv2d": lambda: spatial_perceive(sampler, s, kers, front, back, r),
            "taps": lambda: tap_perceive(sampler, s, kers, front, back, r, args.disc_rank),
        }
        fns = [lambda: sampler.perceive(front, back), lambda: eq1.perceive(front, back), *runs.values()]
        t_acc, t_eq1, *times = interleaved(fns, "cpu", repeats=args.repeats)
        for (name, fn), t in zip(runs.items(), times):
            diff = (fn() - ref)[:, m:-m, m:-m]
            print(
                f"{r} | {t_acc.cpu:.1f} | {t_eq1.cpu:.1f} | {name} | {t.cpu:.1f} | {t.cpu / t_eq1.cpu:.1f} | "
                f"{float(diff.abs().max()):.2e} | {_psnr_of(diff):.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
