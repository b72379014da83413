import json

import pytest

from gazelayer.cli import main
from gazelayer.evaluate import report


def _check_report(out, figures, studies):
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    for fig in figures:
        assert (out / f"{fig}.png").stat().st_size > 5_000, fig
        assert f"{fig}.png" in md and f"{fig}.png" in html
    assert "FAILED" not in md and "<table>" in html
    summary = json.loads((out / "results.json").read_text())
    assert not summary["failed"] and set(summary["results"]) == set(studies)
    # every figure and table has the paper's value, ours, the set-up difference and a verdict
    assert "| figure / table | paper | ours | set-up difference | verdict |" in md
    for s in summary["summary"]:
        assert s["paper"] and s["ours"] and s["setup"]
        assert s["verdict"].split()[0] in ("reproduced", "differs", "calibrated", "beyond"), s
    assert summary["wall_s"] > 0 and len(summary["load_average"]["start"]) == 3
    assert list((out / "cache").glob("*.json"))  # cases cached: a rerun resumes
    return md, summary


def _items(summary) -> str:
    return " ".join(s["item"] for s in summary["summary"])


def test_report_of_three_studies(tmp_path):
    """The report's machinery in the default run: a sweep study (cached cases), two others, the
    figures, the paper's values and verdicts beside ours, results.json and --json."""
    out, js = tmp_path / "r", tmp_path / "summary.json"
    studies = ["diffraction", "contrast", "runtime"]
    argv = ["report", "--out", str(out), "--tiny", "--workers", "1", "--studies", *studies, "--json", str(js)]
    assert main(argv) == 0
    md, summary = _check_report(out, ("fig7", "fig8", "fig14"), studies)
    for name in ("Fig. 7a", "Fig. 7b", "Fig. 8", "Fig. 14"):
        assert name in _items(summary), name
    assert len(summary["results"]["contrast"]["budgets"]) >= 4 and summary["results"]["runtime"]["device"]
    assert {"cases", "checked", "max_gap", "median_gap", "reference"} <= set(
        summary["results"]["contrast"]["convergence"]
    )
    assert "fits checked against the reference optimum" in md
    assert json.loads(js.read_text())["results"].keys() == summary["results"].keys()


@pytest.mark.slow
def test_tiny_report(tmp_path):
    """Every study of the report at the tiny size (the default run covers three of them)."""
    out = tmp_path / "r"
    assert main(["report", "--out", str(out), "--tiny", "--workers", "1"]) == 0
    names = [s[0] for s in report._STUDIES]
    md, summary = _check_report(out, ("fig7", "fig8", "fig9", "fig10", "fig11", "fig13", "fig14"), names)
    for name in ("Table 1", "Fig. 9", "Fig. 10", "Fig. 11", "Fig. 13"):
        assert name in _items(summary), name
    rows = summary["results"]["quality"]["tables"][0]["rows"]
    assert {
        "scene",
        "focus",
        "uncertainty_dpt",
        "display",
        "mse",
        "ssim",
        "psnr",
        "flip",
        "window_px",
    } <= set(rows[0])


def test_failed_study_is_reported(tmp_path, monkeypatch):
    def boom(doc, out, cfg, run):
        raise RuntimeError("broken on purpose")

    monkeypatch.setattr(
        report,
        "_STUDIES",
        [("diffraction", "Diffraction", report._diffraction), ("contrast", "Contrast", boom)],
    )
    summary = report.build_report(tmp_path, "tiny", progress=False)
    assert summary["failed"] == {"contrast": "RuntimeError: broken on purpose"}
    assert "FAILED: RuntimeError: broken on purpose" in (tmp_path / "report.md").read_text()
    assert "diffraction" in summary["results"]
    assert summary["summary"][-1]["verdict"].startswith("FAILED")


def test_invalid(tmp_path):
    with pytest.raises(ValueError, match="size"):
        report.build_report(tmp_path, "huge")
    with pytest.raises(ValueError, match="studies"):
        report.build_report(tmp_path, "tiny", studies=["nope"])


def test_help(capsys):
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    assert "--quick" in capsys.readouterr().out


class TestRuntime:
    def test_rows_and_device(self):
        from gazelayer.evaluate.runtime import iteration_ms

        r = iteration_ms(16, 0.2, iterations=2)
        assert r["n_slices"] == 3 and r["ms_per_iteration"] > 0 and r["device"].startswith("CPU")
        assert len(r["views_per_slice"]) == 3 and r["n_views"] == sum(r["views_per_slice"]) >= 3

    def test_invalid(self):
        from gazelayer.evaluate.runtime import iteration_ms

        with pytest.raises(ValueError, match="back_px"):
            iteration_ms(1, 0.2)
        with pytest.raises(ValueError, match="volume_dpt"):
            iteration_ms(16, 0.0)
        with pytest.raises(ValueError, match="volume_dpt"):
            iteration_ms(16, 1e-300)  # one plane to the planner: nothing to time (a fuzz case)
        with pytest.raises(ValueError, match="center_dpt"):
            iteration_ms(16, 1.0, center_dpt=0.2)
