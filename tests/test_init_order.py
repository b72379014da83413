"""The Fig. 13 study (paper Sec. 5.6) on a tiny window."""

from __future__ import annotations

import json
import math

import pytest

from gazelayer.evaluate.init_order import PAPER_PSNR_DB_AT_10, plot_fig13, run_init_order


@pytest.fixture(scope="module")
def result():
    return run_init_order(
        n_px=24, orders=(1, 2, 10), refine_iterations=2, ntf_iterations=4, n_eval=3, repeats=1
    )


class TestRunInitOrder:
    def test_shape_and_setup(self, result):
        assert result["orders"] == [1, 2, 10]
        assert result["front_px"] == 12 and result["n_px"] == 24
        assert math.isclose(result["front_dpt"], 0.3) and math.isclose(result["back_dpt"], 0.1)
        assert result["eval_focus_dpt"][0] == pytest.approx(0.1) and result["eval_focus_dpt"][
            -1
        ] == pytest.approx(0.3)
        for key in ("closed_form", "refined"):
            assert len(result[key]["psnr_db"]) == len(result[key]["ms"]) == 3
            assert all(math.isfinite(v) and v > 10 for v in result[key]["psnr_db"])
            assert all(v > 0 for v in result[key]["ms"])
        assert result["paper"] == {"order": 10, "psnr_db": PAPER_PSNR_DB_AT_10}
        json.dumps(result)  # JSON-ready

    def test_refinement_does_not_lose_quality(self, result):
        # NTF never increases its objective, so a refined start should not end worse than it began
        for closed, refined in zip(result["closed_form"]["psnr_db"], result["refined"]["psnr_db"]):
            assert refined >= closed - 0.1

    def test_first_order_is_sqrt_split(self, result):
        # m = 1 is p = sqrt(r): worse at the other layer than m = 2, which accounts for the blur
        assert result["closed_form"]["psnr_db"][1] > result["closed_form"]["psnr_db"][0]

    def test_plot(self, result, tmp_path):
        path = tmp_path / "fig13.png"
        plot_fig13(result, path)
        assert path.stat().st_size > 1000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    @pytest.mark.parametrize(
        "kwargs",
        [
            dict(orders=()),
            dict(orders=(0,)),
            dict(n_px=2),
            dict(half_width_dpt=0.0),
            dict(center_dpt=0.05),
            dict(repeats=0),
        ],
    )
    def test_invalid(self, kwargs):
        with pytest.raises(ValueError):
            run_init_order(**kwargs)


def test_cli(tmp_path, capsys):
    from gazelayer.cli import main

    out = tmp_path / "r.json"
    code = main(
        [
            "evaluate",
            "init-order",
            "--size",
            "16",
            "--max-order",
            "2",
            "--refine-iterations",
            "1",
            "--ntf-iterations",
            "2",
            "--n-eval",
            "2",
            "--repeats",
            "1",
            "--json",
            str(out),
        ]
    )
    assert code == 0
    assert json.loads(out.read_text())["orders"] == [1, 2]
    assert "38.65" in capsys.readouterr().out
