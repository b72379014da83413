"""Reusable scratch buffers of one forward model (issue 28): the large temporaries of the accurate
eye's ``perceive`` and adjoint (the spectra, a chunk of filtered spectra, their inverse transforms,
the adjoint's padded products and accumulator) are allocated at the first call and reused by every
later one, so that a repeated call maps no new memory.

A :class:`Workspace` belongs to one sampler (``StackModel.sampler``) and lives as long as it.
What it holds is scratch: no result a caller keeps is ever a workspace buffer, and every buffer is
fully written before it is read in each call (tests: ``tests/test_workspace.py``). Buffers are per
thread (two threads perceiving through one model each get their own), keyed by a name, shape,
dtype and device: a call with another shape replaces the buffer of that name.
"""

from __future__ import annotations

import threading

import torch

__all__ = ["Workspace"]


class Workspace:
    """Named scratch buffers, one set per thread. Not a value: equal only to itself."""

    def __init__(self) -> None:
        self._local = threading.local()

    def _buffers(self) -> dict:
        store = getattr(self._local, "buffers", None)
        if store is None:
            store = self._local.buffers = {}
        return store

    def get(self, name: tuple, shape: tuple[int, ...], like: torch.Tensor, dtype: torch.dtype | None = None):
        """The buffer ``name`` of ``shape`` (``like``'s device, ``dtype`` or ``like``'s), uninitialised
        at its first use and holding whatever the last call left in it after: write it before reading.

        Args:
            name: the buffer's name (a tuple of str and ints: the caller's role for it).
            shape: its shape (elements).
            like: a tensor giving the device (and the dtype unless ``dtype``).
            dtype: the buffer's dtype (default ``like.dtype``).
        """
        dtype = like.dtype if dtype is None else dtype
        shape = tuple(int(s) for s in shape)
        store = self._buffers()
        buf = store.get(name)
        if buf is None or buf.shape != shape or buf.dtype != dtype or buf.device != like.device:
            buf = store[name] = torch.empty(shape, dtype=dtype, device=like.device)
            fresh = True
        else:
            fresh = False
        return buf, fresh

    def nbytes(self) -> int:
        """Bytes held by this thread's buffers."""
        return sum(b.numel() * b.element_size() for b in self._buffers().values())

    def clear(self) -> None:
        """Drop this thread's buffers (the next call allocates them again)."""
        self._buffers().clear()
