"""The Fig. 13 study's mechanics (paper Sec. 5.6): a window whose content lies inside the studied
volume, the planner's panel-aligned steps, and the two-slice NTF baselines. The comparison with the
paper's 38.65 dB lives in the report."""

from __future__ import annotations

import json
import math

import pytest
import torch

from gazelayer.evaluate.init_order import PAPER_PSNR_DB_AT_10, plot_fig13, run_init_order
from gazelayer.evaluate.windows import volume_window
from gazelayer.optics import prototype
from gazelayer.scene import Scene


class TestVolumeWindow:
    def _scene(self):
        """Left half textured at 0.2 dpt, right half textured at 2 dpt, 64 x 64."""
        g = torch.Generator().manual_seed(1)
        color = torch.rand(3, 64, 64, generator=g)
        depth = torch.full((64, 64), 2.0)
        depth[:, :32] = 0.2
        return Scene(color, depth, 64 * prototype().back.pitch_rad)

    def test_picks_the_content_inside_the_volume(self):
        w = volume_window(self._scene(), 16, 0.3, 0.1)
        assert w.col_px + 16 <= 32 and w.focus_dpt == pytest.approx(0.2)
        w = volume_window(self._scene(), 16, 2.5, 1.5)
        assert w.col_px >= 32

    def test_none_inside(self):
        with pytest.raises(ValueError, match="at most 80%"):
            volume_window(self._scene(), 40, 0.3, 0.1)
        with pytest.raises(ValueError, match="far_dpt"):
            volume_window(self._scene(), 16, 0.1, 0.3)


@pytest.fixture(scope="module")
def result():
    return run_init_order(
        n_px=24, orders=(1, 2, 10), refine_iterations=2, ntf_iterations=4, n_eval=3, repeats=1
    )


class TestRunInitOrder:
    def test_setup_and_content(self, result):
        assert result["orders"] == [1, 2, 10]
        assert result["front_px"] == 12 and result["n_px"] == 24
        assert math.isclose(result["front_dpt"], 0.3) and math.isclose(result["back_dpt"], 0.1)
        assert result["eval_focus_dpt"] == pytest.approx([0.1, 0.2, 0.3])
        c = result["content_dpt"]
        assert c["inside"] >= 0.99 and c["min"] <= c["max"]
        assert result["paper"] == {"order": 10, "psnr_db": PAPER_PSNR_DB_AT_10}
        json.dumps(result)

    def test_rows(self, result):
        for key in ("closed_form", "refined"):
            assert len(result[key]["psnr_db"]) == len(result[key]["ms"]) == 3
            assert all(math.isfinite(v) for v in result[key]["psnr_db"])
            assert all(v > 0 for v in result[key]["ms"])
        # a refined run costs its closed form and more
        assert all(r >= c for r, c in zip(result["refined"]["ms"], result["closed_form"]["ms"]))
        assert result["ntf_k"]["iterations"] == 2 and 1 <= result["ntf"]["iterations"] <= 4

    def test_the_order_reaches_the_planner(self, result):
        # the closed form of order 1 ignores the other layer's blur, order 2 does not
        assert result["closed_form"]["psnr_db"][0] != result["closed_form"]["psnr_db"][1]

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
    args = ["evaluate", "init-order", "--size", "16", "--max-order", "2", "--refine-iterations", "1"]
    args += ["--ntf-iterations", "2", "--n-eval", "2", "--repeats", "1", "--json", str(out)]
    assert main(args) == 0
    assert json.loads(out.read_text())["orders"] == [1, 2]
    assert "38.65" in capsys.readouterr().out
