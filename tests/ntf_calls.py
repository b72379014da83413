"""The NTF called with its options as keywords, for tests written against each option by name.

:func:`gazelayer.decompose.ntf` and :func:`~gazelayer.decompose.ntf_steps` take one
:class:`~gazelayer.decompose.NTFSettings`; these helpers build it from the keywords that are its
fields, starting from :data:`OPTIONS_BEFORE_SETTINGS` (what the NTF ran by default before the
settings carried its options: the paper's Eq. 4 to ``tol = 1e-4``), and pass the rest through.
A bad option raises from ``NTFSettings``, inside the caller's ``pytest.raises``.
"""

from __future__ import annotations

import dataclasses

from gazelayer import decompose

#: ``NTFSettings.paper(tol=1e-4)`` (30 iterations, no over-relaxation, momentum or line search).
OPTIONS_BEFORE_SETTINGS = decompose.NTFSettings.paper(tol=1e-4)

_FIELDS = {f.name for f in dataclasses.fields(decompose.NTFSettings)}


def settings(**options) -> decompose.NTFSettings:
    """:data:`OPTIONS_BEFORE_SETTINGS` with ``options`` (fields of ``NTFSettings``) replaced."""
    return dataclasses.replace(OPTIONS_BEFORE_SETTINGS, **options)


def _split(kw: dict) -> tuple[decompose.NTFSettings, dict]:
    return settings(**{k: v for k, v in kw.items() if k in _FIELDS}), {
        k: v for k, v in kw.items() if k not in _FIELDS
    }


def ntf(stack, focus_dpt, weights, geometry, front_px, **kw) -> decompose.NTFResult:
    """:func:`gazelayer.decompose.ntf` with the settings' fields as keywords."""
    s, rest = _split(kw)
    return decompose.ntf(stack, focus_dpt, weights, geometry, front_px, s, **rest)


def ntf_steps(stack, focus_dpt, weights, geometry, front_px, **kw):
    """:func:`gazelayer.decompose.ntf_steps` with the settings' fields as keywords."""
    s, rest = _split(kw)
    return decompose.ntf_steps(stack, focus_dpt, weights, geometry, front_px, s, **rest)
