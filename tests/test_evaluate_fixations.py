"""The fixation study (gazelayer.evaluate.fixations): fixation points, records, summary, CLI."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from gazelayer.evaluate.fixations import (
    CATEGORIES,
    FixationConfig,
    fixation_case,
    fixation_points,
    summarise,
    targets,
)
from gazelayer.fusion import Fusion
from gazelayer.optics import prototype

PITCH = prototype().back.pitch_rad


def test_points_fall_in_their_categories():
    # a far wall at 0.5 dpt, a near block (right half) at 2 dpt, a thin pole 10 px wide at 3 dpt
    d = torch.full((200, 200), 0.5)
    d[:, 120:] = 2.0
    d[:, 40:50] = 3.0
    pts = fixation_points(d, 60, seed=1, margin_px=20, display=prototype(), pitch_rad=PITCH)
    assert [p.category for p in pts[:3]] == list(CATEGORIES)
    for p in pts:
        assert 20 <= p.row_px < 180 and 20 <= p.col_px < 180
        assert p.focus_dpt == float(d[p.row_px, p.col_px])
        if p.category == "thin":
            assert 40 <= p.col_px < 50
        if p.category == "edge":
            # the near side of a step: the pole's sides or the block's left border
            assert p.col_px in (40, 41, 42, 47, 48, 49) or 120 <= p.col_px <= 122


def test_points_outside_the_reach_are_not_used():
    d = torch.full((100, 100), 7.0)  # nearer than the 5 dpt reach
    d[:, :50] = 1.0
    pts = fixation_points(d, 30, seed=0, margin_px=5, display=prototype(), pitch_rad=PITCH)
    assert all(p.focus_dpt == 1.0 for p in pts)
    with pytest.raises(ValueError, match="reach"):
        fixation_points(torch.full((50, 50), 9.0), 3, 0, 5, prototype(), PITCH)


@pytest.fixture(scope="module")
def tiny_case():
    config = FixationConfig.tiny()
    return config, fixation_case(
        {"config": config.to_dict(), "scene": "candle", "accuracy_deg": 2.0, "first": 0, "count": 3}
    )


def test_records_are_consistent(tiny_case):
    config, out = tiny_case
    assert [r["index"] for r in out["records"]] == [0, 1, 2]
    for r in out["records"]:
        assert set(r["strategies"]) == {s.value for s in Fusion}
        for rec in r["strategies"].values():
            assert rec["far_dpt"] <= rec["near_dpt"]
            inside = (
                rec["far_dpt"] - config.miss_tol_dpt
                <= r["focus_dpt"]
                <= rec["near_dpt"] + config.miss_tol_dpt
            )
            assert rec["miss"] is (not inside)
            assert math.isfinite(rec["psnr_db"]) and 0 < rec["ssim"] <= 1 + 1e-6
        # where V and W overlap (U = V * W) the set strategies take the paper's volume
        paper = r["strategies"]["paper"]
        for s in ("cover_gaze", "cover_both"):
            if paper["source"] == "both":
                other = r["strategies"][s]
                assert (other["near_dpt"], other["far_dpt"], other["psnr_db"]) == (
                    paper["near_dpt"],
                    paper["far_dpt"],
                    paper["psnr_db"],
                )


def test_same_fixations_for_every_strategy_and_deterministic(tiny_case):
    config, out = tiny_case
    again = fixation_case(
        {"config": config.to_dict(), "scene": "candle", "accuracy_deg": 2.0, "first": 1, "count": 2}
    )
    assert again["records"] == out["records"][1:]


def test_summary_and_targets():
    recs = [
        {
            "strategies": {
                "paper": {"miss": m, "psnr_db": p},
                "cover_both": {"miss": False, "psnr_db": p - 0.2},
            }
        }
        for m, p in [(True, 20.0), (False, 40.0), (False, 41.0), (True, 25.0)]
    ]
    rows = summarise(recs, [Fusion.PAPER, Fusion.COVER_BOTH], "hall", 1.0)
    assert rows[0] == {
        "strategy": "paper",
        "scene": "hall",
        "accuracy_deg": 1.0,
        "fixations": 4,
        "miss_rate": 0.5,
        "psnr_median_db": 32.5,
        "psnr_p5_db": pytest.approx(20.75),
    }
    t = targets({"records": {"hall@1": recs}}, accuracies=(1.0,))
    both = next(x for x in t if x["strategy"] == "cover_both")
    assert both["miss_rate"] == 0.0 and both["miss_halved"]
    assert both["psnr_median_change_db"] == pytest.approx(-0.2) and both["median_within_0_5_db"]
    assert not both["p5_improves"]

    # Without quality (--no-quality) the PSNR targets are absent, never NaN.
    bare = [{"strategies": {k: {"miss": v["miss"]} for k, v in r["strategies"].items()}} for r in recs]
    for row in targets({"records": {"hall@1": bare}}, accuracies=(1.0,)):
        assert row["psnr_median_change_db"] is None and row["p5_improves"] is None
        assert isinstance(row["miss_halved"], bool)


def test_cli_without_quality_prints_no_nan(tmp_path, capsys):
    from gazelayer.cli import main

    args = ["evaluate", "fixations", "--tiny", "--fixations", "3", "--strategies", "paper", "cover_both"]
    assert main([*args, "--no-quality", "--records", str(tmp_path / "r.json")]) == 0
    printed = capsys.readouterr()
    assert "nan" not in (printed.out + printed.err).lower()
    assert "no quality" in printed.out + printed.err
    assert json.loads((tmp_path / "r.json").read_text())["targets"]


def test_cli_writes_json_table_and_plot(tmp_path):
    from gazelayer.cli import main

    out = tmp_path / "fix.json"
    args = ["evaluate", "fixations", "--tiny", "--fixations", "3", "--strategies", "paper", "posterior"]
    args += ["--json", str(out), "--markdown", str(tmp_path / "t.md"), "--plot", str(tmp_path / "p.png")]
    assert main(args) == 0
    res = json.loads(out.read_text())
    assert (
        set(res) == {"default", "results", "solver", "convergence", "verdict"} and res["default"] == "paper"
    )
    cv = res["convergence"]  # every fit certified, the checked sample's gap to the reference
    assert cv["solver"] == "ntf" and cv["cases"] >= cv["checked"] >= 1
    assert (res["verdict"] is None) == cv["converged"]
    assert len(res["results"]) == 2
    assert (tmp_path / "t.md").read_text().startswith("| scene | accuracy | fixations | paper | posterior |")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    for row in res["results"]:
        assert set(row) == {
            "strategy",
            "scene",
            "accuracy_deg",
            "fixations",
            "miss_rate",
            "psnr_median_db",
            "psnr_p5_db",
        }
        assert row["fixations"] == 3 and 0 <= row["miss_rate"] <= 1
        assert math.isfinite(row["psnr_median_db"]) and row["psnr_p5_db"] <= row["psnr_median_db"]


def test_config_checks():
    with pytest.raises(ValueError, match="eval_px"):
        dataclasses.replace(FixationConfig.tiny(), eval_px=40)
    with pytest.raises(ValueError, match="strategies"):
        dataclasses.replace(FixationConfig.tiny(), strategies=("paper",))
    with pytest.raises(ValueError, match="blink_rate"):
        dataclasses.replace(FixationConfig.tiny(), blink_rate=2.0)
    c = FixationConfig.tiny()
    assert FixationConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_proxy_validation_pairs_the_same_fixations():
    from gazelayer.evaluate.fixations import validate_proxy

    config = dataclasses.replace(FixationConfig.tiny(), strategies=(Fusion.PAPER, Fusion.COVER_BOTH))
    v = validate_proxy(config, fixations=1, validate_px=40, iterations=3)
    assert 1 <= len(v["pairs"]) <= 2
    assert v["mean_abs_diff_db"] <= v["max_abs_diff_db"]
    # one fixation: each strategy's medians are its own frame's PSNR, by the proxy and in full
    assert set(v["medians"]) == {"paper", "cover_both"}
    for by_acc in v["medians"].values():
        (proxy, full) = by_acc[2.0]
        assert [proxy, full] in v["pairs"]


def test_markdown_table_has_a_legend():
    from gazelayer.evaluate import fixations

    res = {
        "results": [
            {"strategy": s, "scene": "hall", "accuracy_deg": 1.0, "fixations": 4, "miss_rate": 0.25,
             "psnr_median_db": p, "psnr_p5_db": p and p - 3}
            for s, p in (("paper", 30.0), ("wide", None))
        ]
    }  # fmt: skip
    md = fixations.markdown_table(res)
    assert "| hall | 1° | 4 | 25% · 30.0 / 27.0 | 25% |" in md
    assert md.endswith(fixations.LEGEND) and "miss rate" in fixations.LEGEND
