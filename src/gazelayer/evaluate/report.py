"""One report of every study (paper Sec. 5): ``report.md`` and ``report.html`` with PNG figures.

:func:`build_report` runs the studies at one of three sizes -- ``"tiny"`` (the test suite's smoke
size), ``"quick"`` (under an hour on a 2-core CPU) and ``"full"`` (the paper's sizes: whole
1440-px images; for a GPU or a Dask cluster) -- and writes the figures (Fig. 7, 8, 9, 10, 11, 13,
14) as PNG and every number as ``results.json``. For every figure and table it puts the paper's
value beside ours, names the set-up differences and gives a verdict -- *reproduced* or *differs*,
with the rule that decided it -- and it says, where the study allows, whether the conclusion
survives when one setting changes at a time (the compute budget, the frequencies, the offset and
uncertainty sampling, the window size). The comparison with the paper lives here, never in a test
tolerance. A study that fails is reported as failed (with its error) and the others still run.
Cases are cached per case under ``DIR/cache``, so an interrupted report resumes.
"""

from __future__ import annotations

import json
import os
import pathlib
import time
import traceback

from gazelayer import atomic
from gazelayer.evaluate import contrast, diffraction, quality, resolution
from gazelayer.evaluate.names import REPORT_STUDIES
from gazelayer.evaluate.report_doc import Doc, convergence_text, md_table, not_converged, value_text
from gazelayer.evaluate.report_quality import fig9_section, fig10_section, quality_section
from gazelayer.evaluate.setup import StudySize
from gazelayer.optics import prototype

__all__ = ["SIZES", "build_report"]

_SMALL = StudySize(n_px=16, ntf_iterations=4, max_views_side=5)
_FIGS = StudySize(n_px=96, ntf_iterations=40, max_views_side=7)

#: Study sizes by report size.
SIZES = {
    "tiny": {
        "contrast": contrast.ContrastConfig(
            sigmas_dpt=(0.03, 0.15, 0.3),
            cpd=(8.0,),
            n_offsets=3,
            width_px=24,
            rows=2,
            ntf_iterations=3,
            max_views_side=3,
            budget_multiples=(1.0, 4.0, 16.0),
            probe_px=None,
            cost_repeats=1,
            converged_iterations=30,  # a smoke size: its certificate may well say "not converged"
        ),
        "quality": [
            quality.QualityConfig(
                scenes=("shelf",),
                uncertainties_dpt=(0.3,),
                tracker_accuracy_deg=(1.0,),
                foci=("front",),
                size=StudySize(n_px=16, ntf_iterations=4, max_views_side=3, n_offsets=3),
                gaze_px=16,
            )
        ],
        "sheet": _SMALL,
        "sheet_offsets": (0.2,),
        "curves": _SMALL,
        "fig10_offsets": (-0.3, 0.0, 0.3),
        "fig10_half_widths": (0.15,),
        "fig11_ratios": (0.5, 1.0),
        "fig11_half_widths": (0.15,),
        "fig11_offsets": (0.0,),
        "runtime": {"resolutions": (16, 24), "volumes_dpt": (0.2, 0.4), "iterations": 2},
        "init_order": {"n_px": 16, "orders": (1, 2, 10), "ntf_iterations": 5, "repeats": 1, "n_eval": 2},
    },
    "quick": {
        "contrast": contrast.ContrastConfig.quick(),
        "quality": [quality.QualityConfig.quick(), quality.QualityConfig.quick_small()],
        "sheet": _FIGS,
        "sheet_offsets": (0.1, 0.3, 0.6),
        "curves": _FIGS,
        "fig10_offsets": (-0.6, -0.5, -0.3, -0.1, 0.0, 0.1, 0.3, 0.5, 0.6),
        "fig10_half_widths": (0.1, 0.3, 0.5),
        "fig11_ratios": (0.25, 0.5, 1.0),
        "fig11_half_widths": (0.15, 0.3),
        "fig11_offsets": (0.0, 0.3),
        "runtime": {"resolutions": (180, 360, 720), "volumes_dpt": (0.2, 0.6, 1.0), "iterations": 2},
        "init_order": {
            "n_px": 128,
            "orders": (1, 2, 4, 6, 8, 10, 12, 16),
            "repeats": 3,
        },
    },
    "full": {
        "contrast": contrast.ContrastConfig.full(),
        "quality": [quality.QualityConfig.full(), quality.QualityConfig.quick()],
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
        "init_order": {"n_px": 512, "orders": tuple(range(1, 17))},
    },
}


# ----------------------------------------------------------------------------------------------
# the studies: each writes its section and returns (result, [summary rows])
# a summary row: {"item", "paper", "ours", "setup", "verdict"}


def _diffraction(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    s = diffraction.prototype_summary()
    sens = diffraction.sensitivity()
    diffraction.plot_fig7(out / "fig7.png")
    doc.table(
        "| quantity | ours | paper |\n|---|---|---|\n"
        f"| view volume, front layer at 4 dpt | {s['front_4dpt_volume_dpt']:.3f} dpt | 0.66 dpt |\n"
        f"| view volume, layers far (back at 0 dpt) | {s['far_volume_dpt']:.3f} dpt (front at {s['far_front_dpt']:.3f} dpt) | 0.44 dpt |\n"
        f"| largest panel gap | {s['max_gap_mm']:.3f} mm | – |"
    )
    doc.p(
        "A calibrated model, not a reproduction: the paper does not state its model. Ours: the diffraction "
        "spot of the front panel's pixel apertures (lobe factor × λ / (fill factor × pitch)) over the panel gap "
        "must stay within one back pixel; the largest gap is mapped to diopters through the 7 cm magnifier. "
        "The three constants enter only through one number, chosen (2.44, 1, 550 nm) so that the front-at-4-dpt "
        "volume is the paper's 0.66 dpt; the far-layer value then follows from the magnifier geometry alone "
        "(a prediction). One constant changed at a time:"
    )
    doc.table(
        md_table(
            ["parameter", "value", "largest gap (mm)", "front at 4 dpt (dpt)", "layers far (dpt)"],
            [
                [
                    r["parameter"] + (" (ours)" if r["default"] else ""),
                    f"{r['value'] * 1e9:.0f} nm" if r["parameter"] == "wavelength_m" else f"{r['value']:g}",
                    f"{r['max_gap_mm']:.2f}",
                    f"{r['front_4dpt_volume_dpt']:.3f}",
                    f"{r['far_volume_dpt']:.3f}",
                ]
                for r in sens
            ],
        )
    )
    doc.img(
        "fig7.png",
        "Fig. 7: diffraction-limited view volume over the two pixel densities, (a) front at 4 dpt, (b) far layers",
    )
    ratio_ok = abs(s["far_volume_dpt"] - 0.44) <= 0.01
    summary = [
        {
            "item": "Fig. 7a: volume, front at 4 dpt",
            "paper": "0.66 dpt",
            "ours": f"{s['front_4dpt_volume_dpt']:.3f} dpt",
            "setup": "model not stated in the paper; our constants calibrated to this number",
            "verdict": "calibrated (not evidence): 0.54-1.29 dpt for other conventions (sensitivity table)",
        },
        {
            "item": "Fig. 7b: volume, layers far",
            "paper": "0.44 dpt",
            "ours": f"{s['far_volume_dpt']:.3f} dpt",
            "setup": "predicted from the calibrated gap by the magnifier geometry",
            "verdict": ("reproduced" if ratio_ok else "differs")
            + " given the calibration (rule: within 0.01 dpt; the ratio of 7a to 7b does not depend on the constant)",
        },
    ]
    return {"prototype": s, "sensitivity": sens}, summary


def _contrast_certificates(doc: Doc, res: dict) -> None:
    """Fig. 8's convergence sentences (one per run to the end) and the overshoot rule's effect."""
    for b in res["budgets"]:
        if "convergence" in b:
            doc.p(convergence_text(b["convergence"], contrast.budget_label(b)))
    over = res["budgets"][-1]["overshoot"]
    doc.p(
        f"Overshoot: the largest raw relative contrast is {over['max_raw_contrast']:.3f}; with the raw ratio the "
        f"converged thresholds would be {value_text(over['raw_thresholds_dpt']['varifocal'])} / "
        f"{value_text(over['raw_thresholds_dpt']['panel_aligned'])} dpt, scored {value_text(res['thresholds_dpt']['varifocal'])} / "
        f"{value_text(res['thresholds_dpt']['panel_aligned'])} dpt."
    )


def _fig8_summary(res: dict) -> list[dict]:
    """Fig. 8's rows of the report's summary: the derived (certified) thresholds beside the
    paper's and every budget's, with the verdicts."""
    sig = res["config"]["sigmas_dpt"]
    last = res["budgets"][-1]
    spacing = max(b - a for a, b in zip(sig, sig[1:]) if a <= 0.125 <= b or a <= 0.08 <= b)

    def verdict(name: str, paper: float) -> str:
        def near(v):
            return v is not None and abs(v - paper) <= spacing

        t = last["thresholds_dpt"][name]
        combos = [(b["thresholds_dpt"][name], b) for b in res["budgets"]] + [
            (v["thresholds_dpt"][name], b) for b in res["budgets"] for v in b["sensitivity"]
        ]
        kept = sum(near(v) for v, _ in combos)
        head = "reproduced" if near(t) else "differs"
        if last.get("verdict"):
            head = f"{head} ({last['verdict']})"
        return (
            f"{head} at convergence (rule: within the σ sampling, {spacing:.2f} dpt); the same holds in {kept} of "
            f"{len(combos)} budget x variant combinations"
        )

    summary = [
        {
            "item": "Fig. 8: varifocal best below",
            "paper": "0.08 dpt",
            "ours": f"derived (certified): {value_text(last['thresholds_dpt']['varifocal'])}; "
            + ", ".join(
                f"{contrast.budget_label(b)}: {value_text(b['thresholds_dpt']['varifocal'])}"
                for b in res["budgets"]
            ),
            "setup": "2-14 cpd (Nyquist), equal compute per budget, cost probe on this CPU",
            "verdict": verdict("varifocal", 0.08),
        },
        {
            "item": "Fig. 8: panel-aligned best below",
            "paper": "0.125 dpt",
            "ours": f"derived (certified): {value_text(last['thresholds_dpt']['panel_aligned'])}; "
            + ", ".join(
                f"{contrast.budget_label(b)}: {value_text(b['thresholds_dpt']['panel_aligned'])}"
                for b in res["budgets"]
            ),
            "setup": "as above",
            "verdict": verdict("panel_aligned", 0.125),
        },
    ]
    return summary


def _contrast(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    config = cfg["contrast"]
    res = contrast.contrast_study(None, config, **run)
    contrast.plot_fig8(res, out / "fig8.png")
    sig = res["config"]["sigmas_dpt"]
    doc.p(
        f"Gratings of {', '.join(f'{f:g}' for f in res['config']['cpd'])} cpd ({config.width_px} x {config.rows} px at the "
        f"prototype's pitch; the panel's Nyquist limit is 15.6 cpd, so not the paper's 20), true focus "
        f"{config.true_dpt:g} dpt, {config.n_offsets} offsets in [-1.5σ, 1.5σ] per σ. Each mode as the paper defines "
        "it, run by the frame planner: varifocal (the DoF image on one plane), panel-aligned (two slices at the "
        "layers, closed form m = 10, then k NTF iterations), layered (a slice every 0.1 dpt, NTF with k' iterations). "
        f"Costs timed in this run on a {config.probe_px or config.width_px}-px cost probe ({res['device']}; stack "
        f"rendering included; made non-decreasing in σ): the closed form costs {res['closed_form_ms']:.1f} ms. Each "
        "budget is converted into the iterations each mode can afford at each σ (– : cannot show anything). "
        "Thresholds: the pair that maximises the area under the contrast of the policy varifocal -> panel-aligned "
        "-> layered (robust to noisy crossings; every crossing listed). Relative contrast is scored "
        "1 - |1 - c| (an overshoot above the ground truth's contrast counts as an error, not a gain). Two named "
        "solvers, each with its own equal-time budgets: `paper` (Eq. 4 from the transparent start) and `ntf` "
        "(the accelerated NTF); the converged budget is `ntf` run to its tolerance and certified."
    )
    _contrast_certificates(doc, res)
    rows = []
    for b in res["budgets"]:
        it = b["iterations"]
        fmt_it = lambda xs: " ".join("–" if x is None else f"{x:.0f}" for x in xs)  # noqa: E731
        rows.append(
            [
                contrast.budget_label(b),
                fmt_it(it["panel_aligned"]),
                fmt_it(it["layered"]),
                value_text(b["thresholds_dpt"]["varifocal"], unit=" dpt"),
                value_text(b["thresholds_dpt"]["panel_aligned"], unit=" dpt"),
                "; ".join(b["threshold_notes"]) or "–",
                ", ".join(f"{x:.3f}" for x in b["crossings"]["panel_aligned_vs_layered"]) or "none",
            ]
        )
    doc.table(
        md_table(
            [
                "budget",
                f"PA iterations per σ ({', '.join(f'{s:g}' for s in sig)})",
                "layered iterations per σ",
                "varifocal below (paper 0.08)",
                "panel-aligned below (paper 0.125)",
                "notes",
                "PA/layered crossings (dpt)",
            ],
            rows,
        )
    )
    for b in (res["budgets"][0], *[b for b in res["budgets"] if b.get("to_tolerance")]):
        doc.p(f"Relative contrast at budget {contrast.budget_label(b)} (mean of the frequencies):")
        doc.table(
            md_table(
                ["display", *[f"σ={s:g}" for s in sig], "largest rise"],
                [
                    [c["display"], *[value_text(v) for v in c["relative_contrast"]], f"{c['max_rise']:.3f}"]
                    for c in b["curves"]
                ],
            )
        )
    last = res["budgets"][-1]
    doc.p("Per frequency, converged budget (forced modes):")
    doc.table(
        md_table(
            ["display", "cpd", *[f"σ={s:g}" for s in sig]],
            [
                [c["display"], f, *[value_text(v) for v in vals]]
                for c in last["curves"]
                if c["display"].startswith("ours_")
                for f, vals in c["per_cpd"].items()
            ],
        )
    )
    mono = res["monotone"]
    doc.p(
        f"Monotonicity in σ (stated noise {mono['tolerance']:g} of relative contrast): "
        + (
            "every curve of every budget is non-increasing within it."
            if not mono["rising_curves"]
            else "curves rising by more: "
            + "; ".join(
                f"{r['display']} ({r.get('solver', 'paper')}) at "
                f"{'converged' if r['converged'] else format(r['budget_ms'], '.0f') + ' ms'}: "
                f"+{r['max_rise']:.3f}"
                for r in mono["rising_curves"]
            )
            + "."
        )
    )
    doc.p("One setting changed at a time (thresholds in dpt, varifocal / panel-aligned; – : none in range):")
    variants = [v["variant"] for v in res["budgets"][0]["sensitivity"]]
    doc.table(
        md_table(
            ["budget", "as run", *variants],
            [
                [
                    contrast.budget_label(b),
                    f"{value_text(b['thresholds_dpt']['varifocal'])} / {value_text(b['thresholds_dpt']['panel_aligned'])}",
                    *[
                        f"{value_text(v['thresholds_dpt']['varifocal'])} / {value_text(v['thresholds_dpt']['panel_aligned'])}"
                        for v in b["sensitivity"]
                    ],
                ]
                for b in res["budgets"]
            ],
        )
    )
    doc.img(
        "fig8.png", "Fig. 8: average relative contrast versus focus uncertainty, one panel per compute budget"
    )
    return res, _fig8_summary(res)


def _gap(g: float | None) -> str:
    return "–" if g is None else f"{100 * g:.3g} %"


def _at10(res: dict, key: str, field: str):
    return res[key][field][res["orders"].index(10)] if 10 in res["orders"] else None


def _fig11(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    res = resolution.resolution_study(
        None, cfg["fig11_ratios"], cfg["fig11_half_widths"], cfg["fig11_offsets"], size=cfg["curves"], **run
    )
    resolution.plot_fig11(res, out / "fig11.png")
    doc.img("fig11.png", f"Fig. 11: PSNR versus front-layer resolution, {cfg['curves'].n_px}-px window")
    doc.p(convergence_text(res["convergence"], "Fig. 11's fits"))
    mono = [all(b >= a for a, b in zip(c["psnr"], c["psnr"][1:])) for c in res["curves"]]
    return res, [
        {
            "item": "Fig. 11: PSNR rises with the front resolution",
            "paper": "yes",
            "ours": f"monotone in {sum(mono)} of {len(mono)} curves",
            "setup": f"{cfg['curves'].n_px}-px window of scene (c), solver {res['solver']}",
            "verdict": not_converged(res, "reproduced" if all(mono) else "differs"),
        }
    ]


def _fig13(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    from gazelayer.evaluate import init_order

    res = init_order.run_init_order(**cfg["init_order"])
    init_order.plot_fig13(res, out / "fig13.png")
    at10 = res["closed_form"]["psnr_db"][res["orders"].index(10)] if 10 in res["orders"] else None
    c = res["content_dpt"]
    doc.p(
        f"Scene (b), a {res['n_px']}-px window whose content lies at {c['min']:.3f}-{c['max']:.3f} dpt "
        f"({c['inside']:.0%} inside the 0.1-0.3 dpt volume), layers at 0.1 and 0.3 dpt, PSNR averaged over "
        f"{len(res['eval_focus_dpt'])} focus distances across the volume. At m = 10: {value_text(at10, '{:.2f}')} dB; "
        f"NTF to convergence (solver {res['ntf']['solver']}, {res['ntf']['iterations']} it.): "
        f"{res['ntf']['psnr_db']:.2f} dB; Eq. 4 for k = {res['ntf_k']['iterations']} (solver {res['ntf_k']['solver']}): "
        f"{res['ntf_k']['psnr_db']:.2f} dB, {_gap(res['ntf_k']['gap'])} above the optimum; the closed form refined by k "
        f"at m = 10: {_gap(_at10(res, 'refined', 'gap'))} above it. Paper (its own scene (b), 1440 px): "
        f"{res['paper']['psnr_db']:.2f} dB at m = 10."
    )
    doc.p(convergence_text(res["convergence"], "Fig. 13's converged baseline"))
    doc.img("fig13.png", "Fig. 13: PSNR and runtime versus decomposition order")
    close = at10 is not None and abs(at10 - res["paper"]["psnr_db"]) <= 1.0
    same = at10 is not None and abs(at10 - res["ntf"]["psnr_db"]) <= 1.0
    return res, [
        {
            "item": "Fig. 13: PSNR at m = 10",
            "paper": "38.65 dB",
            "ours": f"{value_text(at10, '{:.2f}')} dB",
            "setup": f"our rendering of scene (b), {res['n_px']}-px window inside the volume",
            "verdict": ("reproduced" if close else "differs") + " (rule: within 1 dB)",
        },
        {
            "item": "Fig. 13: closed form about as good as iterative NTF",
            "paper": "roughly the same",
            "ours": f"{value_text(at10, '{:.2f}')} vs {res['ntf']['psnr_db']:.2f} dB",
            "setup": f"as above; NTF: solver {res['ntf']['solver']}",
            "verdict": not_converged(res, ("reproduced" if same else "differs") + " (rule: within 1 dB)"),
        },
    ]


def _fig14(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    from gazelayer.evaluate import runtime

    res = runtime.runtime_study(progress=False, **cfg["runtime"])
    runtime.plot_fig14(res, out / "fig14.png")
    doc.p(f"Device: {res['device']}. The paper's numbers are for an NVIDIA RTX 6000 Ada at 1440 px.")
    doc.table(
        md_table(
            [
                "back px",
                "volume (dpt)",
                "slices",
                "pupil views (all slices)",
                "ms / iteration",
                "first step ms",
            ],
            [
                [
                    r["back_px"],
                    f"{r['volume_dpt']:.2f}",
                    r["n_slices"],
                    r["n_views"],
                    f"{r['ms_per_iteration']:.1f}",
                    f"{r['first_step_ms']:.1f}",
                ]
                for r in res["rows"]
            ],
        )
    )
    doc.img("fig14.png", "Fig. 14: ms per NTF iteration and pupil views versus view volume")
    by = {}
    for r in res["rows"]:
        by.setdefault(r["back_px"], []).append(r["ms_per_iteration"])
    mono = {px: all(b >= a for a, b in zip(v, v[1:])) for px, v in by.items()}
    return res, [
        {
            "item": "Fig. 14: ms per iteration grows with the volume",
            "paper": "yes (RTX 6000 Ada)",
            "ours": ", ".join(f"{px} px: {'yes' if ok else 'no'}" for px, ok in mono.items()),
            "setup": res["device"],
            "verdict": "reproduced"
            if all(mono.values())
            else "differs (timing noise or overheads at small sizes)",
        }
    ]


#: the function of every study of :data:`gazelayer.evaluate.names.REPORT_STUDIES`, by name.
_FUNCTIONS = {
    "diffraction": _diffraction,
    "contrast": _contrast,
    "quality": quality_section,
    "fig9": fig9_section,
    "fig10": fig10_section,
    "resolution": _fig11,
    "init_order": _fig13,
    "runtime": _fig14,
}
#: ``(name, title, function)`` of every study, in the report's order.
_STUDIES = [(name, title, _FUNCTIONS[name]) for name, title in REPORT_STUDIES.items()]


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
        ``{"size", "results": {study: result}, "summary": [{"item", "paper", "ours", "setup",
        "verdict"}], "failed": {study: error}, "seconds": {study: s}, "wall_s", "cpu_s",
        "load_average": {"start", "end"}, "files": the names written (:func:`write_report`)}``.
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
    load_start = os.getloadavg()
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    sections = Doc()
    results, failed, seconds, summary = {}, {}, {}, []
    for name, title, fn in _STUDIES:
        if name not in chosen:
            continue
        sections.h(2, title)
        t0 = time.perf_counter()
        try:
            results[name], rows = fn(sections, out, cfg, run)
            summary.extend(rows)
        except Exception as exc:  # a failed study is reported, the others still run
            if isinstance(exc, OSError) and exc.errno in atomic.NO_ROOM:
                raise  # a full disk is no failed study: exit 2 naming the path (gazelayer.cli)
            failed[name] = f"{type(exc).__name__}: {exc}"
            sections.p(f"FAILED: {failed[name]}")
            summary.append(
                {"item": title, "paper": "–", "ours": "–", "setup": "–", "verdict": f"FAILED: {failed[name]}"}
            )
            traceback.print_exc()
        seconds[name] = time.perf_counter() - t0
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    load_end = os.getloadavg()
    doc = Doc()
    doc.h(1, f"gazelayer evaluation report ({size})")
    doc.p(
        f"Every number below comes from this package's own simulation of the prototype ({prototype().back.n_px} px "
        "back, 46 deg), run through the frame planner as the runtime runs it, judged by the eye model of "
        "gazelayer.layers / gazelayer.render. The paper's values are beside ours; a verdict says whether ours "
        "reproduces it and by which rule."
    )
    doc.table(
        md_table(
            ["figure / table", "paper", "ours", "set-up difference", "verdict"],
            [[s["item"], s["paper"], s["ours"], s["setup"], s["verdict"]] for s in summary],
        )
    )
    doc.blocks.extend(sections.blocks)
    doc.h(2, "Run")
    doc.p(
        f"Wall time {wall:.0f} s ({wall / 60:.1f} min), CPU time of this process {cpu:.0f} s"
        f"{'' if (workers or 1) <= 1 else ' (workers not counted)'}; load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.1f}' for x in load_start)} at the start and {', '.join(f'{x:.1f}' for x in load_end)} at "
        f"the end, on {os.cpu_count()} cores."
    )
    doc.table(
        "| study | seconds |\n|---|---|\n" + "\n".join(f"| {k} | {v:.1f} |" for k, v in seconds.items())
    )
    res = {
        "size": size,
        "results": results,
        "summary": summary,
        "failed": failed,
        "seconds": seconds,
        "wall_s": wall,
        "cpu_s": cpu,
        "load_average": {"start": list(load_start), "end": list(load_end)},
    }
    res["files"] = write_report(out, doc.markdown(), doc.html(f"gazelayer report ({size})"), res)
    return res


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
