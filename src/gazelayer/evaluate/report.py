"""One report of every study (paper Sec. 5): ``report.md`` and ``report.html`` with PNG figures.

:func:`build_report` runs the studies at one of three sizes -- ``"tiny"`` (the test suite's smoke
size, seconds to a minute), ``"quick"`` (minutes on a 2-core CPU) and ``"full"`` (hours on a
CPU; use a GPU or a Dask cluster) -- and writes the figures (Fig. 7, 8, 9, 10, 11, 13, 14) as
PNG, the tables side by side with the paper's values, and every number as ``results.json``. A
study that fails is reported as failed (with its error) and the others still run. Cases are
cached per case under ``DIR/cache``, so an interrupted report resumes.
"""

from __future__ import annotations

import html
import json
import pathlib
import time
import traceback

from gazelayer import atomic
from gazelayer.evaluate import contrast, diffraction, quality, resolution
from gazelayer.evaluate.setup import StudySize
from gazelayer.optics import prototype

__all__ = ["SIZES", "build_report"]

#: Study sizes by report size.
SIZES = {
    "tiny": {
        "contrast": contrast.ContrastConfig(
            sigmas_dpt=(0.01, 0.1, 0.3),
            cpd=(8.0,),
            n_offsets=3,
            width_px=32,
            size=StudySize(n_px=32, ntf_iterations=6, max_views_side=5),
        ),
        "quality": quality.QualityConfig(
            scenes=("shelf",),
            uncertainties_dpt=(0.3,),
            foci=("front",),
            size=StudySize(n_px=16, ntf_iterations=6, max_views_side=5, n_offsets=3),
        ),
        "sheet": StudySize(n_px=16, ntf_iterations=4, max_views_side=5),
        "sheet_offsets": (0.2,),
        "curves": StudySize(n_px=16, ntf_iterations=4, max_views_side=5),
        "fig10_offsets": (-0.3, 0.0, 0.3),
        "fig10_half_widths": (0.15,),
        "fig11_ratios": (0.5, 1.0),
        "fig11_half_widths": (0.15,),
        "fig11_offsets": (0.0,),
        "runtime": {"resolutions": (16, 24), "volumes_dpt": (0.2, 0.4), "iterations": 2},
        "init_order": {"n_px": 16, "orders": (1, 2, 4), "ntf_iterations": 5, "repeats": 1, "n_eval": 2},
    },
    "quick": {
        "contrast": contrast.ContrastConfig.quick(),
        "quality": quality.QualityConfig.quick(),
        "sheet": quality.QualityConfig.quick().size,
        "sheet_offsets": (0.1, 0.3, 0.6),
        "curves": quality.QualityConfig.quick().size,
        "fig10_offsets": (-0.6, -0.3, 0.0, 0.3, 0.6),
        "fig10_half_widths": (0.1, 0.3, 0.5),
        "fig11_ratios": (0.25, 0.5, 1.0),
        "fig11_half_widths": (0.15, 0.3),
        "fig11_offsets": (0.0, 0.3),
        "runtime": {"resolutions": (32, 64, 96), "volumes_dpt": (0.2, 0.6, 1.0), "iterations": 2},
        "init_order": {"n_px": 64, "orders": (1, 2, 4, 6, 8, 10, 12), "ntf_iterations": 30, "repeats": 1},
    },
    "full": {
        "contrast": contrast.ContrastConfig.full(),
        "quality": quality.QualityConfig.full(),
        "sheet": quality.QualityConfig.full().size,
        "sheet_offsets": (0.1, 0.3, 0.6),
        "curves": quality.QualityConfig.full().size,
        "fig10_offsets": tuple(round(-0.8 + 0.1 * i, 2) for i in range(17)),
        "fig10_half_widths": (0.1, 0.2, 0.3, 0.5),
        "fig11_ratios": (0.25, 0.5, 0.75, 1.0),
        "fig11_half_widths": (0.15, 0.3),
        "fig11_offsets": (0.0, 0.15, 0.3),
        "runtime": {
            "resolutions": (360, 720, 1440),
            "volumes_dpt": (0.2, 0.4, 0.6, 0.8, 1.0),
            "iterations": 3,
        },
        "init_order": {"n_px": 256, "orders": tuple(range(1, 17))},
    },
}


class _Doc:
    """Blocks rendered to Markdown and to HTML."""

    def __init__(self) -> None:
        self.blocks: list[tuple] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, md: str) -> None:
        self.blocks.append(("table", md))

    def img(self, name: str, caption: str) -> None:
        self.blocks.append(("img", name, caption))

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "table":
                out.append(b[1])
            else:
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        out = [
            f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
            "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}"
            "img{max-width:100%}figcaption{font-style:italic;font-size:13px}</style></head><body>",
        ]
        for b in self.blocks:
            if b[0] == "h":
                out.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                out.append(f"<p>{html.escape(b[1])}</p>")
            elif b[0] == "table":
                rows = [r for r in b[1].strip().splitlines() if not set(r) <= set("|-: ")]
                cells = [[html.escape(c.strip()) for c in r.strip().strip("|").split("|")] for r in rows]
                body = "".join(
                    "<tr>"
                    + "".join(f"<{'th' if i == 0 else 'td'}>{c}</{'th' if i == 0 else 'td'}>" for c in row)
                    + "</tr>"
                    for i, row in enumerate(cells)
                )
                out.append(f"<table>{body}</table>")
            else:
                out.append(
                    f"<figure><img src='{html.escape(b[1])}'><figcaption>{html.escape(b[2])}</figcaption></figure>"
                )
        out.append("</body></html>")
        return "\n".join(out)


def _diffraction(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    s = diffraction.prototype_summary()
    diffraction.plot_fig7(out / "fig7.png")
    doc.table(
        "| quantity | ours | paper |\n|---|---|---|\n"
        f"| view volume, front layer at 4 dpt | {s['front_4dpt_volume_dpt']:.3f} dpt | 0.66 dpt |\n"
        f"| view volume, layers far (back at 0 dpt) | {s['far_volume_dpt']:.3f} dpt (front at {s['far_front_dpt']:.3f} dpt) | 0.44 dpt |\n"
        f"| largest panel gap | {s['max_gap_mm']:.3f} mm | – |"
    )
    doc.p(
        "Model: the diffraction spot of the front panel's pixel apertures (Airy first-zero diameter "
        "2.44 λ/p_front, λ = 550 nm) over the panel gap must stay within one back pixel; the gap is "
        "mapped to diopters through the 7 cm magnifier. The paper does not state its model; the "
        "constant 2.44 is our choice (2 would give 0.81 / 0.53 dpt)."
    )
    doc.img(
        "fig7.png",
        "Fig. 7: diffraction-limited view volume over the two pixel densities, (a) front at 4 dpt, (b) far layers",
    )
    return s


def _contrast(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    res = contrast.contrast_study(None, cfg["contrast"], **run)
    contrast.plot_fig8(res, out / "fig8.png")
    th = res["thresholds_dpt"] or {}
    fmt = lambda v: "–" if v is None else f"{v:.3f} dpt"  # noqa: E731
    doc.table(
        "| threshold (half-width) | ours | paper |\n|---|---|---|\n"
        f"| varifocal below | {fmt(th.get('varifocal'))} | 0.08 dpt |\n"
        f"| panel-aligned below | {fmt(th.get('panel_aligned'))} | 0.125 dpt |"
    )
    if "threshold_error" in res:
        doc.p(f"Where our simulation disagrees with the paper: {res['threshold_error']}.")
    head = "| display | " + " | ".join(f"σ={s:g}" for s in res["curves"][0]["sigma_dpt"]) + " |"
    lines = [head, "|" + "---|" * (1 + len(res["curves"][0]["sigma_dpt"]))]
    for c in res["curves"]:
        lines.append(f"| {c['display']} | " + " | ".join(f"{v:.3f}" for v in c["relative_contrast"]) + " |")
    doc.table("\n".join(lines))
    doc.img("fig8.png", "Fig. 8: average relative contrast versus focus uncertainty")
    return res


def _quality(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    res = quality.table1(None, cfg["quality"], **run)
    o = res["ordering"]
    size = cfg["quality"].size
    doc.p(
        f"Windows of {size.n_px} px of the full field at the prototype's pitch, one per focus: the front / "
        "centre / back true focus distances come from the whole scene's depth (95th and 5th percentiles in "
        "dpt and their midpoint), and each window is centred on the gaze at a textured surface at that "
        "depth, beside a depth edge where there is one; the true focus is that surface's depth. NTF at most "
        f"{size.ntf_iterations} iterations, at most {size.max_views_side} pupil views per side in the "
        f"decompositions, {size.n_offsets} offsets in ±σ. Each cell is ours (paper). The static light field and "
        "the conventional display ignore the inferred focus, so their rows do not change with σ."
    )
    lines = ["| scene | focus | looked for (dpt) | true focus (dpt) | gaze (deg) |", "|---|---|---|---|---|"]
    for name, wins in res["windows"].items():
        for f, w in wins.items():
            lines.append(
                f"| {quality.SCENE_LABELS.get(name, name)} | {f} | {w['target_dpt']:.2f} | {w['focus_dpt']:.2f} "
                f"| ({w['gaze_deg'][0]:+.1f}, {w['gaze_deg'][1]:+.1f}) |"
            )
    doc.table("\n".join(lines))
    doc.table(quality.markdown_table(res["rows"]))
    doc.table(quality.markdown_table(res["rows"], ("psnr", "flip"), with_paper=False))
    doc.p(
        f"Table 1's finding on our simulation ({o['cells']} cells): ours has lower MSE than the static light "
        f"field in {o['ours_below_static_lf']:.0%} of the cells, than the conventional display in "
        f"{o['ours_below_conventional']:.0%}, and at most the varifocal display's in {o['ours_at_most_varifocal']:.0%}."
    )
    if o["exceptions"]:
        focus = {(r["scene"], r["focus"]): r["focus_dpt"] for r in res["rows"]}
        doc.p(
            "Where our simulation disagrees with the paper's ordering: "
            + "; ".join(
                f"{e['scene']} {e['focus']} ({focus[(e['scene'], e['focus'])]:.2f} dpt) σ={e['uncertainty_dpt']:g}: ours "
                f"{e['ours_mse']:.2f} vs {e['versus']} {e['other_mse']:.2f}"
                for e in o["exceptions"]
            )
            + "."
        )
        if any(e["versus"] == "conventional" for e in o["exceptions"]):
            doc.p(
                "Why (checked with uncapped decompositions: up to 200 NTF iterations and Eq. 1's full pupil "
                "sampling narrow the gaps but do not close them): these true foci lie close to the conventional "
                "plane (0.5 dpt), so the conventional display's all-in-focus image is seen nearly in focus, while "
                "ours spreads the image over a 2σ-wide volume whose two layers -- the front one at half the back "
                "panel's resolution -- cannot reproduce the in-focus detail exactly; the wider the volume, the "
                "larger the loss. The paper does not state its focus distances, and it measures whole "
                "1440-pixel images rather than a window around the gaze."
            )
    return res


def _fig9(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    res = quality.picture_sheet(out / "fig9.png", "candle", offsets=cfg["sheet_offsets"], size=cfg["sheet"])
    doc.img(
        "fig9.png", f"Fig. 9: perceived images and SSIM maps, scene (c), true focus {res['true_dpt']:.2f} dpt"
    )
    return res


def _fig10(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    res = quality.offset_curves(
        None, "candle", 1.0, cfg["fig10_half_widths"], cfg["fig10_offsets"], cfg["curves"], **run
    )
    quality.plot_fig10(res, out / "fig10.png")
    doc.img(
        "fig10.png",
        "Fig. 10: PSNR / SSIM / FLIP versus focus offset for several volume sizes, scene (c), 1 dpt",
    )
    return res


def _fig11(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    res = resolution.resolution_study(
        None, cfg["fig11_ratios"], cfg["fig11_half_widths"], cfg["fig11_offsets"], size=cfg["curves"], **run
    )
    resolution.plot_fig11(res, out / "fig11.png")
    doc.img("fig11.png", "Fig. 11: PSNR versus front-layer resolution")
    return res


def _fig13(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    from gazelayer.evaluate import init_order

    res = init_order.run_init_order(**cfg["init_order"])
    init_order.plot_fig13(res, out / "fig13.png")
    doc.p(f"Paper (its scene (b), 1440 px): {res['paper']['psnr_db']:.2f} dB at m = 10.")
    doc.img("fig13.png", "Fig. 13: PSNR and runtime versus decomposition order")
    return res


def _fig14(doc: _Doc, out: pathlib.Path, cfg: dict, run: dict) -> dict:
    from gazelayer.evaluate import runtime

    res = runtime.runtime_study(progress=False, **cfg["runtime"])
    runtime.plot_fig14(res, out / "fig14.png")
    doc.p(f"Device: {res['device']}. The paper's numbers are for an NVIDIA RTX 6000 Ada at 1440 px.")
    doc.table(
        "| back px | volume (dpt) | slices | ms / iteration |\n|---|---|---|---|\n"
        + "\n".join(
            f"| {r['back_px']} | {r['volume_dpt']:.2f} | {r['n_slices']} | {r['ms_per_iteration']:.1f} |"
            for r in res["rows"]
        )
    )
    doc.img("fig14.png", "Fig. 14: ms per NTF iteration versus view volume")
    return res


_STUDIES = [
    ("diffraction", "Diffraction-limited view volume (Sec. 5.1, Fig. 7)", _diffraction),
    ("contrast", "Contrast and mode thresholds (Sec. 5.2, Fig. 8)", _contrast),
    ("quality", "Image quality (Sec. 5.3, Table 1)", _quality),
    ("fig9", "Picture sheet (Fig. 9)", _fig9),
    ("fig10", "Quality versus focus offset (Fig. 10)", _fig10),
    ("resolution", "Front-layer resolution (Sec. 5.4, Fig. 11)", _fig11),
    ("init_order", "Initialisation order (Sec. 5.6, Fig. 13)", _fig13),
    ("runtime", "Runtime (Sec. 5.7, Fig. 14)", _fig14),
]


def build_report(
    out_dir,
    size: str = "quick",
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    studies=None,
    progress: bool = True,
) -> dict:
    """Run the studies and write ``out_dir/report.md``, ``report.html``, ``results.json`` and the
    PNG figures.

    Args:
        out_dir: output directory (created); its ``cache/`` holds the per-case cache.
        size: ``"tiny"``, ``"quick"`` or ``"full"`` (:data:`SIZES`).
        scheduler: a Dask scheduler address ``tcp://HOST:PORT`` for the sweeps, or ``None``.
        workers: local worker processes for the sweeps (default: 1, in this process; see
            :func:`gazelayer.evaluate.sweep.run_cases`).
        studies: names of the studies to run (default: all), among ``diffraction, contrast,
            quality, fig9, fig10, resolution, init_order, runtime``.

    Returns:
        ``{"results": {study: result}, "failed": {study: error}, "seconds": {study: s}}``.
    """
    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
    names = [s[0] for s in _STUDIES]
    chosen = names if studies is None else list(studies)
    bad = [s for s in chosen if s not in names]
    if bad:
        raise ValueError(f"studies must be among {names}, got {bad}")
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = SIZES[size]
    run = {"scheduler": scheduler, "workers": workers, "cache_dir": out / "cache", "progress": progress}
    doc = _Doc()
    doc.h(1, f"gazelayer evaluation report ({size})")
    doc.p(
        f"Every number below comes from this package's own simulation of the prototype ({prototype().back.n_px} px "
        "back, 46 deg), on windows of its field at its angular pitch; the paper's values are shown beside ours."
    )
    results, failed, seconds = {}, {}, {}
    for name, title, fn in _STUDIES:
        if name not in chosen:
            continue
        doc.h(2, title)
        t0 = time.perf_counter()
        try:
            results[name] = fn(doc, out, cfg, run)
        except Exception as exc:  # a failed study is reported, the others still run
            failed[name] = f"{type(exc).__name__}: {exc}"
            doc.p(f"FAILED: {failed[name]}")
            traceback.print_exc()
        seconds[name] = time.perf_counter() - t0
    doc.h(2, "Run")
    doc.table(
        "| study | seconds |\n|---|---|\n" + "\n".join(f"| {k} | {v:.1f} |" for k, v in seconds.items())
    )
    summary = {"size": size, "results": results, "failed": failed, "seconds": seconds}
    summary["files"] = write_report(out, doc.markdown(), doc.html(f"gazelayer report ({size})"), summary)
    return summary


REPORT_FILES = ("report.md", "report.html", "results.json")
"""The report's files in ``DIR``; a run with a failed study writes ``*.partial.*`` beside a
previous complete report instead (:func:`write_report`)."""


def write_report(out: pathlib.Path, markdown: str, html_text: str, summary: dict) -> list[str]:
    """Write the report's files atomically (:mod:`gazelayer.atomic`); returns their names.

    A run in which a study failed never replaces a previous report: if ``out`` holds one
    (``results.json``), this run goes to ``report.partial.md``, ``report.partial.html`` and
    ``results.partial.json`` beside it. A run without failures writes :data:`REPORT_FILES` and
    removes stale partial files."""
    partial = bool(summary["failed"]) and (out / "results.json").exists()
    names = [n.replace(".", ".partial.", 1) for n in REPORT_FILES] if partial else list(REPORT_FILES)
    texts = (markdown, html_text, json.dumps(summary, indent=1, default=str))
    for name, text in zip(names, texts):
        atomic.write_text(out / name, text)
    if not summary["failed"]:
        for name in REPORT_FILES:
            (out / name.replace(".", ".partial.", 1)).unlink(missing_ok=True)
    return names
