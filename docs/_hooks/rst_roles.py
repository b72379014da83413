"""A mkdocs hook: show the docstrings' reStructuredText roles as plain code.

The docstrings cite other objects the Sphinx way (``:func:`name```, ``:class:`Name```); the
Google-style parser keeps the role's name in front of the code span. This drops it, so that
``:func:`estimate_focus``` reads as ``estimate_focus`` in the API reference.
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:py:)?(?:func|class|data|attr|meth|mod|exc|obj|const):(<code>)")


def on_page_content(html: str, **kwargs: object) -> str:
    """Remove the role prefix before every code span of a rendered page."""
    return _ROLE.sub(r"\1", html)
