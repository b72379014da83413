"""The report's sections on image quality: Table 1 (with the tracked rows and the window-size
variants), Fig. 9 and Fig. 10 (:mod:`gazelayer.evaluate.quality`, :mod:`gazelayer.evaluate.pictures`).
Each section writes itself into the document and returns ``(result, [summary rows])``, as every
section of :mod:`gazelayer.evaluate.report` does."""

from __future__ import annotations

import pathlib

from gazelayer.evaluate import pictures, quality
from gazelayer.evaluate.report_doc import Doc, convergence_text, md_table, not_converged, value_text

__all__ = ["quality_section", "fig9_section", "fig10_section"]


def _quality_tracked(doc: Doc, all_rows: list[dict]) -> None:
    """Table 1's tracked rows: how the planner used the tracker, beside the given-volume row."""
    tracked = [r for r in all_rows if r["display"].startswith("ours_tracked")]
    given = {
        (r["window_px"], r["scene"], r["focus"], r["uncertainty_dpt"]): r["mse"]
        for r in all_rows
        if r["display"] == "ours"
    }
    if tracked:
        doc.p(
            "The tracked rows: how the planner used the tracker (mean volume near - far, share of draws with the true focus inside, modes):"
        )
        doc.table(
            md_table(
                [
                    "window",
                    "row",
                    "scene",
                    "focus",
                    "σ (accuracy)",
                    "volume (dpt)",
                    "inside",
                    "modes",
                    "MSE",
                    "ours MSE",
                ],
                [
                    [
                        f"{r['window_px']} px",
                        r["display"],
                        r["scene"],
                        r["focus"],
                        f"{r['uncertainty_dpt']:g} ({r['accuracy_deg']:g} deg)",
                        f"{r['volume_dpt']:.2f}",
                        f"{r['inside']:.0%}",
                        ", ".join(f"{k} {v}" for k, v in r["modes"].items()),
                        f"{r['mse']:.2f}",
                        value_text(
                            given.get((r["window_px"], r["scene"], r["focus"], r["uncertainty_dpt"])),
                            "{:.2f}",
                        ),
                    ]
                    for r in tracked
                ],
            )
        )


def _quality_variants(doc: Doc, results: list[dict]) -> None:
    """Table 1's claim with one setting changed at a time (the offsets), per window size."""
    # one setting changed: the offsets (the ends only), per window size
    variants = []
    for res in results:
        n = res["config"]["size"]["n_px"]
        m = res["config"]["size"]["n_offsets"]
        if m >= 3:
            keep = [0, m - 1]
            sub = [
                dict(
                    r,
                    mse=sum(r["per_offset"]["mse"][i] for i in keep) / 2,
                    ssim=sum(r["per_offset"]["ssim"][i] for i in keep) / 2,
                )
                if len(r["per_offset"]["mse"]) == m
                else r
                for r in res["rows"]
            ]
            o = quality.ordering(sub)
            variants.append(
                [
                    f"{n} px",
                    f"offsets ±σ only (2 of {m})",
                    f"{o['best_mse']} / {o['cells']}",
                    f"{o['best_ssim']} / {o['cells']}",
                ]
            )
        o = res["ordering"]["ours"] if "ours" in res["ordering"] else None
        if o:
            variants.append(
                [f"{n} px", "as run", f"{o['best_mse']} / {o['cells']}", f"{o['best_ssim']} / {o['cells']}"]
            )
    doc.p("One setting changed at a time (ours, cells where it is best):")
    doc.table(md_table(["window", "variant", "lowest MSE", "highest SSIM"], variants))


def quality_section(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    results = [quality.table1(None, c, **run) for c in cfg["quality"]]
    for r in results:
        doc.p(convergence_text(r["convergence"], f"Table 1 at {r['config']['size']['n_px']} px"))
    main = results[0]
    size = cfg["quality"][0].size
    sizes = [r["config"]["size"]["n_px"] for r in results]
    doc.p(
        f"Windows of {' and '.join(f'{n} px' for n in sizes)} of the full 1440-px field at the prototype's pitch "
        "(the paper: whole images). One gaze per focus: the front / centre / back true foci come from the whole "
        "scene's depth (95th and 5th percentiles in dpt and their midpoint); the gaze goes to a textured surface at "
        "that depth (a 160-px search window), and the evaluated window is centred on it. NTF at most "
        f"{size.ntf_iterations} iterations, at most {size.max_views_side} pupil views per side in the decompositions "
        f"(the judging eye is never capped), {size.n_offsets} offsets in ±σ. Ours, tracked: a simulated 1 / 2 / 3 deg "
        "tracker through the frame planner (U, its weights, the 95 % volume, the mode). Diffraction-limited: the "
        f"planner's volume cut to a panel gap of {main['max_gap_m'] * 1e3:.2f} mm (Sec. 5.1). Rows per window size: "
        + "; ".join(f"{r['config']['size']['n_px']} px: {', '.join(r['config']['rows'])}" for r in results)
        + ". Each cell is ours "
        "(paper). Static LF and conventional ignore the inferred focus, so their rows do not change with σ."
    )
    lines = [["scene", "focus", "looked for (dpt)", "true focus (dpt)", "gaze (deg)"]]
    body = []
    for name, wins in main["windows"].items():
        for f, w in wins.items():
            body.append(
                [
                    quality.SCENE_LABELS.get(name, name),
                    f,
                    f"{w['target_dpt']:.2f}",
                    f"{w['focus_dpt']:.2f}",
                    f"({w['gaze_deg'][0]:+.1f}, {w['gaze_deg'][1]:+.1f})",
                ]
            )
    doc.table(md_table(lines[0], body))
    all_rows = [r for res in results for r in res["rows"]]
    doc.table(quality.markdown_table(all_rows))
    doc.table(quality.markdown_table(main["rows"], ("psnr", "flip"), with_paper=False))
    claims = []
    for res in results:
        n = res["config"]["size"]["n_px"]
        for o in res["ordering"].values():
            claims.append(
                [f"{n} px", o["ours"], f"{o['best_mse']} / {o['cells']}", f"{o['best_ssim']} / {o['cells']}"]
            )
            for v in o["versus"].values():
                claims[-1].append(f"MSE {v['mse']}, SSIM {v['ssim']}")
    doc.p("The paper's claim, ours best in every cell (lowest MSE, highest SSIM), cell by cell:")
    doc.table(
        md_table(
            [
                "window",
                "row",
                "lowest MSE",
                "highest SSIM",
                "≥ varifocal (cells)",
                "≥ static LF",
                "≥ conventional",
            ],
            claims,
        )
    )
    findings = []
    for res in results:
        n = res["config"]["size"]["n_px"]
        focus = {(r["scene"], r["focus"]): r["focus_dpt"] for r in res["rows"]}
        for e in res["ordering"].get("ours", {"exceptions": []})["exceptions"]:
            findings.append(
                [
                    f"{n} px",
                    quality.SCENE_LABELS.get(e["scene"], e["scene"]),
                    f"{e['focus']} ({focus[(e['scene'], e['focus'])]:.2f} dpt)",
                    f"{e['uncertainty_dpt']:g}",
                    e["metric"],
                    f"{e['ours']:.3f}",
                    f"{e['versus']} {e['other']:.3f}",
                ]
            )
    if findings:
        doc.p("Findings: every cell where ours (the paper's given-volume row) is not the best:")
        doc.table(md_table(["window", "scene", "focus", "σ", "metric", "ours", "better"], findings))
    _quality_tracked(doc, all_rows)
    _quality_variants(doc, results)
    summary = []
    for res in results:
        n = res["config"]["size"]["n_px"]
        o = res["ordering"].get("ours")
        if not o:
            continue
        full = o["best_both"] == o["cells"]
        summary.append(
            {
                "item": f"Table 1 ({n}-px windows): ours best in every cell",
                "paper": "all 27 cells (36 with Middlebury)",
                "ours": f"MSE {o['best_mse']}/{o['cells']}, SSIM {o['best_ssim']}/{o['cells']}",
                "setup": f"{n}-px windows around the gaze (paper: whole 1440-px images), solver "
                f"{res['config']['size']['solver']}",
                "verdict": not_converged(
                    res,
                    "reproduced"
                    if full
                    else f"differs in {o['cells'] - o['best_both']} cells (listed as findings)",
                ),
            }
        )
    for res in results:
        for key, label in (
            ("ours_tracked", "tracked"),
            ("ours_clamped", "diffraction-limited"),
            ("ours_tracked_clamped", "tracked, diffraction-limited"),
        ):
            o = res["ordering"].get(key)
            if o:
                summary.append(
                    {
                        "item": f"Table 1 ({res['config']['size']['n_px']}-px windows): ours, {label}, best",
                        "paper": "not in the paper",
                        "ours": f"MSE {o['best_mse']}/{o['cells']}, SSIM {o['best_ssim']}/{o['cells']}",
                        "setup": f"{res['config']['size']['n_px']}-px windows",
                        "verdict": "beyond the paper",
                    }
                )
    return {"tables": results}, summary


def fig9_section(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    res = pictures.picture_sheet(out / "fig9.png", "candle", offsets=cfg["sheet_offsets"], size=cfg["sheet"])
    doc.img(
        "fig9.png",
        f"Fig. 9: perceived images and SSIM maps, scene (c), true focus {res['true_dpt']:.2f} dpt, "
        f"{cfg['sheet'].n_px}-px window",
    )
    doc.p(convergence_text(res["convergence"], "Fig. 9's fits"))
    best, worst = res["ssim"]["ours best"], res["ssim"]["ours worst"]
    others = [
        max(res["ssim"][k][i] for k in ("conventional", "varifocal", "static_lf")) for i in range(len(best))
    ]
    ok_best = all(b > o for b, o in zip(best, others))
    return res, [
        {
            "item": "Fig. 9: ours best beats the others at every offset",
            "paper": "yes (qualitative)",
            "ours": "SSIM " + ", ".join(f"{b:.3f} vs {o:.3f}" for b, o in zip(best, others)),
            "setup": f"{cfg['sheet'].n_px}-px window of scene (c), solver {res['solver']}",
            "verdict": not_converged(res, "reproduced" if ok_best else "differs"),
        },
        {
            "item": "Fig. 9: ours worst better only at the smallest offset",
            "paper": "yes (qualitative)",
            "ours": "SSIM " + ", ".join(f"{w:.3f} vs {o:.3f}" for w, o in zip(worst, others)),
            "setup": "as above",
            "verdict": not_converged(
                res,
                "reproduced"
                if (worst[0] > others[0] and not all(w > o for w, o in zip(worst, others)))
                else "differs",
            ),
        },
    ]


def fig10_section(doc: Doc, out: pathlib.Path, cfg: dict, run: dict):
    res = pictures.offset_curves(
        None, "candle", 1.0, cfg["fig10_half_widths"], cfg["fig10_offsets"], cfg["curves"], **run
    )
    pictures.plot_fig10(res, out / "fig10.png")
    doc.img(
        "fig10.png",
        f"Fig. 10: PSNR / SSIM / FLIP versus focus offset for several volume sizes, scene (c), "
        f"{res['true_dpt']:.2f} dpt, {cfg['curves'].n_px}-px window; dashed: the single-slice ceiling",
    )
    doc.p(convergence_text(res["convergence"], "Fig. 10's fits"))
    doc.p(
        f"PSNR (dB) of ours (solver {res['solver']}) beside its physical ceiling, the same two layers fitted "
        "to the one slice the eye sees (solver ntf, converged budget): where the two agree, the display and "
        "not the solver sets the limit; the rest of the gap is what the volume's other slices cost."
    )
    doc.table(_fig10_table(res))
    inside = [
        p
        for c in res["curves"]
        for e, p in zip(c["offset_dpt"], c["psnr"])
        if abs(e) <= c["half_width_dpt"] + 1e-9
    ]
    low = min(inside) if inside else None
    rising = []  # the PSNR at the offsets nearest the volume's bounds (inside) against the centre
    for c in res["curves"]:
        at = dict(zip(c["offset_dpt"], c["psnr"]))
        inner = [e for e in at if 0 < abs(e) <= c["half_width_dpt"] + 1e-9]
        if 0.0 in at and inner:
            edge = max(abs(e) for e in inner)
            rising.append(min(at[e] for e in inner if abs(abs(e) - edge) < 1e-9) > at[0.0])
    return res, [
        {
            "item": "Fig. 10: PSNR ≥ 30 dB with the focus inside the volume",
            "paper": "never below 30 dB",
            "ours": f"lowest {value_text(low, '{:.1f}')} dB",
            "setup": f"{cfg['curves'].n_px}-px window, surface at {res['true_dpt']:.2f} dpt, solver {res['solver']}",
            "verdict": not_converged(res, "reproduced" if low is not None and low >= 30 else "differs"),
        },
        {
            "item": "Fig. 10: quality rises towards the volume's bounds",
            "paper": "yes",
            "ours": f"bound > centre in {sum(rising)} of {len(rising)} volumes",
            "setup": "as above",
            "verdict": not_converged(res, "reproduced" if rising and all(rising) else "differs"),
        },
    ]


def _fig10_table(res: dict) -> str:
    """Fig. 10's PSNR beside its single-slice ceiling: one row per volume, one column per offset."""
    offsets = res["curves"][0]["offset_dpt"] if res["curves"] else []
    rows = []
    for c in res["curves"]:
        top = c.get("ceiling", {}).get("psnr") or [None] * len(c["psnr"])
        rows.append(
            [f"{2 * c['half_width_dpt']:.1f} dpt"]
            + [f"{v:.1f} / {'–' if t is None else f'{t:.1f}'}" for v, t in zip(c["psnr"], top)]
        )
    return md_table(["volume", *(f"ε {e:+.1f}: ours / ceiling" for e in offsets)], rows)
