"""The DCT-II machinery of the symmetric-edge closed form (paper Sec. 3.5; see
:mod:`gazelayer.panel_aligned`): unnormalised DCT-II and its inverse by one real FFT of the same
length (Makhoul's reordering), and pixel replication / area mean of an integer resolution ratio
applied in that domain, so that the mirror-extended periodic problem is solved on the original
grids. Small helper vectors are computed on the input's device at each call (no process-wide
caches)."""

from __future__ import annotations

import math

import torch

__all__ = ["dct2", "idct2", "replicate_dct", "area_mean_dct"]


def _dct_twiddle(
    n: int, scale: float, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """``scale cos`` and ``scale sin`` of ``pi k / 2N`` for ``k = 0 .. N // 2`` (computed on
    ``device``: a few hundred values, cheaper than a transform)."""
    theta = math.pi * torch.arange(n // 2 + 1, device=device, dtype=torch.float64) / (2 * n)
    return (scale * theta.cos()).to(dtype), (scale * theta.sin()).to(dtype)


def _every(x: torch.Tensor, dim: int, start: int) -> torch.Tensor:
    """``x`` at indices ``start, start + 2, ...`` along ``dim`` (a view)."""
    index = [slice(None)] * x.ndim
    index[dim] = slice(start, None, 2)
    return x[tuple(index)]


def _dct(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Unnormalised DCT-II along ``dim`` (Makhoul's reordering and one real FFT of the same length):
    ``X_k = 2 sum_n x_n cos(pi k (2n + 1) / 2N)``, the spectrum of the half-sample symmetric
    extension (length ``2N``) at its first ``N`` frequencies, up to the phase ``exp(i pi k / 2N)``.
    A real transfer function applied there and :func:`_idct` therefore equal the circular
    convolution of the mirror-extended signal, cropped. With ``z = rfft(v) exp(-i pi k / 2N)``,
    ``X_k = 2 Re z_k`` and ``X_{N-k} = -2 Im z_k``, in real arithmetic."""
    n = x.shape[dim]
    v = torch.cat([_every(x, dim, 0), _every(x, dim, 1).flip(dim)], dim=dim)
    z = torch.view_as_real(torch.fft.rfft(v, dim=dim))
    re, im = z[..., 0], z[..., 1]
    cos2, sin2 = (_along(t, dim, x.ndim) for t in _dct_twiddle(n, 2.0, x.device, x.dtype))
    head = torch.addcmul(re * cos2, im, sin2)
    tail = torch.addcmul(re * sin2, im, cos2, value=-1.0)  # X_{N-k} = -2 Im z_k
    return torch.cat([head, tail.narrow(dim, 1, (n + 1) // 2 - 1).flip(dim)], dim=dim)


def _idct(big_x: torch.Tensor, dim: int) -> torch.Tensor:
    """Inverse of :func:`_dct` along ``dim``: ``V_k = exp(i pi k / 2N) (X_k - i X_{N-k}) / 2`` for
    ``k <= N // 2`` (``X_N = 0``), ``v = irfft(V)``, undo the reordering."""
    n = big_x.shape[dim]
    m = n // 2 + 1
    head = big_x.narrow(dim, 0, m)
    tail = torch.cat(
        [torch.zeros_like(big_x.narrow(dim, 0, 1)), big_x.narrow(dim, n - m + 1, m - 1).flip(dim)], dim=dim
    )  # X_{N-k}
    cos, sin = (_along(t, dim, big_x.ndim) for t in _dct_twiddle(n, 0.5, big_x.device, big_x.dtype))
    spec = torch.complex(
        torch.addcmul(head * cos, tail, sin), torch.addcmul(head * sin, tail, cos, value=-1.0)
    )
    v = torch.fft.irfft(spec, n=n, dim=dim)
    half = (n + 1) // 2
    x = torch.empty_like(v)
    _every(x, dim, 0).copy_(v.narrow(dim, 0, half))
    _every(x, dim, 1).copy_(v.narrow(dim, half, n - half).flip(dim))
    return x


def _dct2(x: torch.Tensor) -> torch.Tensor:
    return _dct(_dct(x, -1), -2)


def _idct2(x: torch.Tensor) -> torch.Tensor:
    return _idct(_idct(x, -2), -1)


def _replication_dct(n: int, ratio: int, device: torch.device, dtype: torch.dtype):
    """Pixel replication by ``ratio`` (``n -> ratio n`` samples) in the domain of :func:`_dct`:
    ``X_k = g_k E_k`` with ``g_k = sum_r cos(pi k (2r + 1 - ratio) / (2 ratio n))`` (the block's
    mean of the finer cosine) and ``E`` the DCT-II ``Y`` of length ``n`` continued beyond ``n`` by
    its symmetries, ``Y_n = 0``, ``Y_{2n - k} = -Y_k``, ``Y_{k + 2n} = -Y_k`` (:func:`_continue`).
    Returns ``g`` and the weights of the adjoint map, the area mean ``D = U^T / ratio``:
    ``(1 / ratio^2) L_n g^T L_{ratio n}^{-1}`` with ``L = diag(2, 1, 1, ...)`` (the squared norms of
    the unnormalised DCT-II rows, over ``2N``), as ``(g / L_{ratio n}, L_n / ratio^2)``."""
    k = torch.arange(ratio * n, device=device, dtype=torch.float64)
    g = sum(torch.cos(math.pi * k * (2 * r + 1 - ratio) / (2 * ratio * n)) for r in range(ratio))
    lam_hi = torch.ones(ratio * n, device=device, dtype=torch.float64)
    lam_hi[0] = 2.0
    lam_lo = torch.ones(n, device=device, dtype=torch.float64)
    lam_lo[0] = 2.0
    return tuple(v.to(dtype) for v in (g, g / lam_hi, lam_lo / ratio**2))


def _along(v: torch.Tensor, dim: int, ndim: int) -> torch.Tensor:
    shape = [1] * ndim
    shape[dim] = v.shape[0]
    return v.reshape(shape)


def _continue(y: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
    """The DCT-II ``y`` (length ``n`` along ``dim``) continued to ``n_hi`` frequencies by its
    symmetries (see :func:`_replication_dct`): blocks ``[Y_0..Y_{n-1}, 0, -Y_{n-1}..-Y_1]``, every
    other block of ``2n`` negated."""
    n = y.shape[dim]
    period = torch.cat(
        [y, torch.zeros_like(y.narrow(dim, 0, 1)), -y.narrow(dim, 1, n - 1).flip(dim)], dim=dim
    )
    reps = -(-n_hi // (2 * n))
    if reps > 1:
        period = torch.cat([period if b % 2 == 0 else -period for b in range(reps)], dim=dim)
    return period.narrow(dim, 0, n_hi)


def _fold(x: torch.Tensor, dim: int, n: int) -> torch.Tensor:
    """Adjoint of :func:`_continue`: ``n_hi`` continued frequencies summed back onto the ``n``
    they came from."""
    n_hi = x.shape[dim]
    shape = list(x.shape)
    shape[dim] = n
    out = x.new_zeros(shape)
    for b, start in enumerate(range(0, n_hi, 2 * n)):
        sign = 1.0 if b % 2 == 0 else -1.0
        length = min(2 * n, n_hi - start)
        head = min(n, length)
        out.narrow(dim, 0, head).add_(x.narrow(dim, start, head), alpha=sign)
        tail = length - n - 1  # frequencies 2n - k of this block, k = n - 1 down to n - tail
        if tail > 0:
            out.narrow(dim, n - tail, tail).add_(x.narrow(dim, start + n + 1, tail).flip(dim), alpha=-sign)
    return out


def _replicate_dct(y: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
    """:func:`_up_axis` (integer ratio) of a signal given by its :func:`_dct` along ``dim``."""
    n = y.shape[dim]
    if n == n_hi:
        return y
    g, _, _ = _replication_dct(n, n_hi // n, y.device, y.dtype)
    return _continue(y, dim, n_hi) * _along(g, dim, y.ndim)


def _area_mean_dct(x: torch.Tensor, dim: int, n_lo: int) -> torch.Tensor:
    """The area mean (``D``, integer ratio) of a signal given by its :func:`_dct` along ``dim``."""
    n_hi = x.shape[dim]
    if n_lo == n_hi:
        return x
    _, weight, scale = _replication_dct(n_lo, n_hi // n_lo, x.device, x.dtype)
    return _fold(x * _along(weight, dim, x.ndim), dim, n_lo) * _along(scale, dim, x.ndim)


def dct2(x: torch.Tensor) -> torch.Tensor:
    """:func:`_dct` along both image axes."""
    return _dct2(x)


def idct2(x: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`dct2`."""
    return _idct2(x)


def replicate_dct(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Pixel replication to ``hw`` (integer ratio) of a signal given by its :func:`dct2`."""
    return _replicate_dct(_replicate_dct(x, -2, hw[0]), -1, hw[1])


def area_mean_dct(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """The area mean to ``hw`` (integer ratio) of a signal given by its :func:`dct2`."""
    return _area_mean_dct(_area_mean_dct(x, -2, hw[0]), -1, hw[1])
