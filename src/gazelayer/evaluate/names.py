"""The report's studies by name, in the report's order, with their titles: imports nothing, so
that ``gazelayer report --help`` and its check of ``--studies`` need no torch.
:mod:`gazelayer.evaluate.report` runs them."""

from __future__ import annotations

__all__ = ["REPORT_STUDIES"]

#: name -> title of every study of ``gazelayer report``, in the report's order.
REPORT_STUDIES = {
    "diffraction": "Diffraction-limited view volume (Sec. 5.1, Fig. 7)",
    "contrast": "Contrast and mode thresholds at equal compute (Sec. 5.2, Fig. 8)",
    "quality": "Image quality (Sec. 5.3, Table 1)",
    "fig9": "Picture sheet (Fig. 9)",
    "fig10": "Quality versus focus offset (Fig. 10)",
    "resolution": "Front-layer resolution (Sec. 5.4, Fig. 11)",
    "init_order": "Initialisation order (Sec. 5.6, Fig. 13)",
    "runtime": "Runtime (Sec. 5.7, Fig. 14)",
}
