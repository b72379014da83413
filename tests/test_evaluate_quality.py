import json
import math

import pytest

from gazelayer.evaluate import quality as q
from gazelayer.evaluate.setup import StudySize, spec_from_dict, spec_to_dict
from gazelayer.optics import prototype

TINY = StudySize(n_px=24, ntf_iterations=10, max_views_side=5, n_offsets=3)


class TestPaperTable:
    def test_transcription(self):
        assert len(q.PAPER_TABLE1) == 3 * 3 * 4 * 3
        assert q.PAPER_TABLE1[(0.3, "hall", "front", "ours")] == {"mse": 17.50, "ssim": 0.989}
        assert q.PAPER_TABLE1[(0.9, "hall", "back", "conventional")]["mse"] == 714.58
        assert q.PAPER_TABLE1[(0.6, "candle", "center", "static_lf")]["mse"] == 1193.05

    def test_paper_ordering_mostly_holds_in_the_paper(self):
        rows = [
            {"scene": sc, "focus": f, "uncertainty_dpt": s, "display": d, "mse": v["mse"]}
            for (s, sc, f, d), v in q.PAPER_TABLE1.items()
        ]
        o = q.ordering(rows)
        assert o["cells"] == 27
        assert o["ours_below_static_lf"] == o["ours_below_conventional"] == o["ours_at_most_varifocal"] == 1.0
        assert o["exceptions"] == []


class TestSceneWindows:
    def test_three_windows_on_the_whole_scenes_depth(self):
        wins = q.scene_windows("shelf", prototype(), 24)
        assert set(wins) == set(q.FOCI)
        assert wins["front"].focus_dpt > wins["center"].focus_dpt > wins["back"].focus_dpt
        assert len({(v.row_px, v.col_px) for v in wins.values()}) == 3

    def test_window_at(self):
        win = q.window_at("candle", prototype(), 24, 1.0)
        assert win.focus_dpt == pytest.approx(1.0, abs=0.05) and win.n_px == 24


class TestQualityCase:
    def _case(self, kind, inferred, true, half=0.3):
        win = q.scene_windows("shelf", prototype(), TINY.n_px)["front"]
        return {
            "scene": "shelf",
            "window": [win.row_px, win.col_px],
            "kind": kind,
            "spec": spec_to_dict(prototype()),
            "size": TINY.to_dict(),
            "thresholds": [0.08, 0.125],
            "true_dpt": [true],
            "inferred_dpt": inferred,
            "half_width_dpt": half,
        }

    def test_varifocal_in_focus_is_perfect(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        r = q.quality_case(self._case("varifocal", d, d))
        m = r["metrics"][0]
        assert m["mse"] == pytest.approx(0.0, abs=1e-6)
        assert (
            m["psnr"] > 90
            and m["ssim"] == pytest.approx(1.0, abs=1e-6)
            and m["flip"] == pytest.approx(0.0, abs=1e-6)
        )

    def test_defocus_degrades(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        near = q.quality_case(self._case("varifocal", d + 0.2, d))["metrics"][0]
        far = q.quality_case(self._case("varifocal", d + 0.8, d))["metrics"][0]
        assert 0 < near["mse"] < far["mse"]

    def test_window_must_fit(self):
        case = dict(self._case("conventional", 1.0, 1.0), window=[1430, 0])
        with pytest.raises(ValueError, match="does not fit"):
            q.quality_case(case)

    def test_json_round_trip_of_the_spec(self):
        assert spec_from_dict(spec_to_dict(prototype())) == prototype()


def test_invalid_config():
    with pytest.raises(ValueError, match="scenes"):
        q.QualityConfig(scenes=("nope",))
    with pytest.raises(ValueError, match="uncertainties_dpt"):
        q.QualityConfig(uncertainties_dpt=(-0.3,))
    with pytest.raises(ValueError, match="foci"):
        q.QualityConfig(foci=("middle",))


def test_markdown_layout():
    rows = [
        {
            "scene": "hall",
            "focus": f,
            "uncertainty_dpt": 0.3,
            "display": d,
            "mse": 1.0,
            "ssim": 0.9,
            "psnr": 30.0,
            "flip": 0.1,
            "paper_mse": 2.0,
            "paper_ssim": 0.8,
        }
        for f in q.FOCI
        for d in ("ours", "varifocal", "static_lf", "conventional")
    ]
    md = q.markdown_table(rows).splitlines()
    assert len(md) == 2 + 4
    assert md[2].startswith("| 0.3 dpt | (a) hall | Ours | 1.00 (2.00)")


def _sweep_ordering(tmp_path, scenes_foci, cells):
    rows = []
    for scenes, foci in scenes_foci:
        config = q.QualityConfig(scenes=scenes, uncertainties_dpt=(0.3, 0.6), foci=foci, size=TINY)
        res = q.table1(None, config, workers=1, cache_dir=tmp_path, progress=False)
        json.dumps(res)
        rows += res["rows"]
    assert {r["display"] for r in rows} == {"ours", "varifocal", "static_lf", "conventional"}
    keys = {
        "scene",
        "focus",
        "focus_dpt",
        "uncertainty_dpt",
        "display",
        "mse",
        "ssim",
        "psnr",
        "flip",
        "gaze_deg",
    }
    assert all(keys <= set(r) and all(math.isfinite(r[k]) for k in ("mse", "ssim", "flip")) for r in rows)
    covered = [r for r in rows if abs(r["focus_dpt"] - 0.5) > 1.3]
    o = q.ordering(covered)
    assert o["cells"] == cells
    assert o["ours_below_static_lf"] == 1.0
    assert o["ours_below_conventional"] == 1.0, o["exceptions"]
    assert o["ours_at_most_varifocal"] >= 0.8


def test_small_sweep_ordering(tmp_path):
    """Table 1's finding on a tiny sweep: ours beats static LF and conventional in every cell and
    is at most varifocal in at least 80 % of them.

    Cells: the true foci more than 1.3 dpt from the conventional plane (0.5 dpt): scene (c) at its
    front (3.1 dpt) and centre (1.8 dpt) focus, each at sigma = 0.3 and 0.6 dpt. Where the eye
    focuses within a few tenths of a diopter of that plane the conventional display is nearly exact
    and beats ours in our simulation (see ``test_conventional_wins_at_its_own_plane`` and the
    README), so those cells are not covered here. The slow run adds the shelf
    (``test_sweep_ordering_two_scenes``).
    """
    _sweep_ordering(tmp_path, [(("candle",), ("front", "center"))], cells=4)


@pytest.mark.slow
def test_sweep_ordering_two_scenes(tmp_path):
    """As :func:`test_small_sweep_ordering`, plus the shelf at its front focus (2.2 dpt; its centre,
    1.2 dpt, is run but not covered): six cells."""
    _sweep_ordering(tmp_path, [(("candle", "shelf"), ("front", "center"))], cells=6)


def test_conventional_wins_at_its_own_plane():
    """The documented exception to Table 1's ordering: the hall's centre focus (0.57 dpt) lies
    0.07 dpt from the conventional plane, whose image is then nearly in focus, while ours pays
    the layered decomposition's loss (0.6 dpt volume, offsets -0.3 / 0 / +0.3 dpt)."""
    win = q.scene_windows("hall", prototype(), TINY.n_px)["center"]
    assert abs(win.focus_dpt - 0.5) < 0.1
    base = {
        "scene": "hall",
        "window": [win.row_px, win.col_px],
        "spec": spec_to_dict(prototype()),
        "size": TINY.to_dict(),
        "thresholds": [0.08, 0.125],
        "true_dpt": [win.focus_dpt],
    }
    conv = q.quality_case(dict(base, kind="conventional", inferred_dpt=win.focus_dpt, half_width_dpt=0.0))
    ours = [
        q.quality_case(dict(base, kind="ours", inferred_dpt=win.focus_dpt + e, half_width_dpt=0.3))
        for e in (-0.3, 0.0, 0.3)
    ]
    assert conv["metrics"][0]["mse"] < sum(r["metrics"][0]["mse"] for r in ours) / 3


class TestStudySize:
    def test_round_trip_and_invalid(self):
        assert StudySize.from_dict(TINY.to_dict()) == TINY
        with pytest.raises(ValueError, match="n_px"):
            StudySize(n_px=4)
        with pytest.raises(ValueError, match="max_views_side"):
            StudySize(max_views_side=0)

    def test_offsets(self):
        from gazelayer.evaluate.setup import offsets_dpt

        assert offsets_dpt(0.3, 3) == pytest.approx([-0.3, 0.0, 0.3])
        assert offsets_dpt(0.2, 5, 1.5) == pytest.approx([-0.3, -0.15, 0.0, 0.15, 0.3])
        assert offsets_dpt(0.3, 1) == [0.0]
