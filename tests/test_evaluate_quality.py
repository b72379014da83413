"""The Table 1 study's mechanics (Sec. 5.3): windows, one case per row kind (the tracked one through
the frame planner), the cell-by-cell claim check on rows whose answer is known, and one tiny sweep's
bookkeeping. No test selects the cells that pass or compares with the paper's numbers: the report
carries that comparison, every cell of it."""

import json
import math

import pytest

from gazelayer.evaluate import pictures
from gazelayer.evaluate import quality as q
from gazelayer.evaluate.setup import StudySize, spec_from_dict, spec_to_dict
from gazelayer.evaluate.windows import FocusWindow
from gazelayer.optics import prototype

TINY = StudySize(n_px=24, ntf_iterations=6, max_views_side=5, n_offsets=3)


class TestWindows:
    def test_three_windows_on_the_whole_scenes_depth(self):
        wins = q.scene_windows("shelf", prototype(), 24)
        assert set(wins) == set(q.FOCI)
        assert wins["front"].focus_dpt > wins["center"].focus_dpt > wins["back"].focus_dpt
        assert len({(v.row_px, v.col_px) for v in wins.values()}) == 3

    def test_window_at(self):
        win = q.window_at("candle", prototype(), 24, 1.0)
        assert win.focus_dpt == pytest.approx(1.0, abs=0.05) and win.n_px == 24

    def test_window_origin_centres_and_stays_inside(self):
        g = FocusWindow(100, 200, 20, 1.0, 1.0, (0.0, 0.0))
        assert q.window_origin(g, 60, 1440, 1440) == (80, 180, 60)  # centre (110, 210) kept
        edge = FocusWindow(0, 1430, 10, 1.0, 1.0, (0.0, 0.0))
        assert q.window_origin(edge, 100, 1440, 1440) == (0, 1340, 100)
        assert q.window_origin(g, 1440, 500, 741) == (0, 0, 500)  # whole height of a wide image


def _case(row, inferred, true, half=0.3, window=None, **extra):
    win = q.scene_windows("shelf", prototype(), TINY.n_px)["front"]
    case = {
        "scene": "shelf",
        "window": window or [win.row_px, win.col_px],
        "n_px": TINY.n_px,
        "row": row,
        "spec": spec_to_dict(prototype()),
        "size": TINY.to_dict(),
        "thresholds": [0.08, 0.125],
        "true_dpt": [true],
        "inferred_dpt": inferred,
        "half_width_dpt": half,
        "max_gap_m": None,
        "tracker": None,
    }
    case.update(extra)
    return case


class TestQualityCase:
    def test_varifocal_in_focus_is_perfect(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        m = q.quality_case(_case("varifocal", d, d))["metrics"][0]
        assert m["mse"] == pytest.approx(0.0, abs=1e-6) and m["psnr"] > 90
        assert m["ssim"] == pytest.approx(1.0, abs=1e-6) and m["flip"] == pytest.approx(0.0, abs=1e-6)

    def test_defocus_degrades(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        near = q.quality_case(_case("varifocal", d + 0.2, d))["metrics"][0]
        far = q.quality_case(_case("varifocal", d + 0.8, d))["metrics"][0]
        assert 0 < near["mse"] < far["mse"]

    def test_ours_reports_its_volume(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        r = q.quality_case(_case("ours", d + 0.1, d, half=0.3))
        assert r["mode"] == "layered" and r["volume_dpt"] == pytest.approx([d + 0.4, d - 0.2])
        assert r["inside"] == [True]

    def test_clamped_volume_is_cut_to_the_gap(self):
        d = q.scene_windows("shelf", prototype(), TINY.n_px)["front"].focus_dpt
        from gazelayer.evaluate.diffraction import max_gap_m, volume_dpt

        r = q.quality_case(_case("ours_clamped", d, d, half=0.6, max_gap_m=max_gap_m(329, 706)))
        near, far = r["volume_dpt"]
        assert near - far == pytest.approx(volume_dpt(329, 706, near), abs=0.006) and near - far < 1.0

    def test_tracked_row_runs_the_planner_on_the_whole_field(self):
        """A nearly perfect tracker looking at a surface: the planner's U holds that surface only, so
        it chooses varifocal at its depth and the eye sees the ground truth."""
        w = q.scene_windows("shelf", prototype(), TINY.n_px)["front"]
        tracker = {"accuracy_deg": 0.02, "seed": 3, "gaze_rad": list(w.gaze_rad), "smoothing_s": 0.05}
        r = q.quality_case(_case("ours_tracked", None, w.focus_dpt, None, tracker=tracker))
        assert r["inside"] == [True] and r["volume_dpt"][0] - r["volume_dpt"][1] < 0.05
        assert r["metrics"][0]["psnr"] > 35

    def test_tracked_row_on_a_scene_narrower_than_the_field(self):
        """Middlebury's depth map spans 741 px of the 1440-px field: the tracked row's planner runs on
        the field the map spans (a reading looked up on the whole display's grid was refused)."""
        w = q.scene_windows("middlebury", prototype(), TINY.n_px)["front"]
        tracker = {"accuracy_deg": 0.02, "seed": 3, "gaze_rad": list(w.gaze_rad), "smoothing_s": 0.05}
        case = _case("ours_tracked", None, w.focus_dpt, None, tracker=tracker)
        case.update(scene="middlebury", window=[w.row_px, w.col_px])
        r = q.quality_case(case)
        near, far = r["volume_dpt"]
        assert near - far < 0.05
        # the volume is a depth seen around the gazed pixel of the map (looked up on its own grid)
        sc = q._full("middlebury", prototype())
        row, col = sc.pixel_at(w.gaze_rad)
        around = sc.depth_dpt[row - 3 : row + 4, col - 3 : col + 4]
        assert float(around.min()) - 0.01 <= far <= near <= float(around.max()) + 0.01
        assert r["metrics"][0]["psnr"] > 30

    def test_window_must_fit(self):
        with pytest.raises(ValueError, match="does not fit"):
            q.quality_case(_case("conventional", 1.0, 1.0, window=[1430, 0]))

    def test_json_round_trip_of_the_spec(self):
        assert spec_from_dict(spec_to_dict(prototype())) == prototype()


class TestTrackedReading:
    def test_deterministic_and_near_the_truth_for_a_good_tracker(self):
        a = q.tracked_reading(0.01, (0.05, -0.02), 2.0, seed=7)
        assert a == q.tracked_reading(0.01, (0.05, -0.02), 2.0, seed=7)
        assert a.gaze_rad == pytest.approx((0.05, -0.02), abs=1e-3)
        assert a.vergence_dpt == pytest.approx(2.0, abs=0.05) and a.accuracy_deg == 0.01

    def test_error_grows_with_the_accuracy(self):
        def spread(acc):
            errs = [q.tracked_reading(acc, (0.0, 0.0), 1.0, seed=s).vergence_dpt - 1.0 for s in range(40)]
            return math.sqrt(sum(e * e for e in errs) / len(errs))

        assert spread(0.5) < spread(2.0)


def _rows(cells):
    """Synthetic Table 1 rows: ``cells`` maps (scene, window_px) -> {display: (mse, ssim)}."""
    return [
        {
            "scene": sc,
            "focus": "front",
            "uncertainty_dpt": 0.3,
            "window_px": n,
            "display": d,
            "mse": m,
            "ssim": s,
        }
        for (sc, n), ds in cells.items()
        for d, (m, s) in ds.items()
    ]


class TestOrdering:
    def test_counts_and_findings(self):
        rows = _rows(
            {
                ("hall", 160): {
                    "ours": (1, 0.9),
                    "varifocal": (2, 0.8),
                    "static_lf": (3, 0.7),
                    "conventional": (4, 0.6),
                },
                ("hall", 64): {
                    "ours": (5, 0.9),
                    "varifocal": (2, 0.95),
                    "static_lf": (3, 0.7),
                    "conventional": (4, 0.6),
                },
                ("shelf", 160): {
                    "ours": (2, 0.8),
                    "varifocal": (2, 0.8),
                    "static_lf": (3, 0.7),
                    "conventional": (1, 0.6),
                },
            }
        )
        o = q.ordering(rows)
        assert o["cells"] == 3 and o["best_mse"] == 1 and o["best_ssim"] == 2 and o["best_both"] == 1
        assert o["versus"]["varifocal"] == {"mse": 2, "ssim": 2}  # a tie counts as at least as good
        assert o["versus"]["conventional"] == {"mse": 1, "ssim": 3}
        found = {(e["scene"], e["window_px"], e["metric"], e["versus"]) for e in o["exceptions"]}
        assert found == {
            ("hall", 64, "mse", "varifocal"),
            ("hall", 64, "mse", "static_lf"),
            ("hall", 64, "mse", "conventional"),
            ("hall", 64, "ssim", "varifocal"),
            ("shelf", 160, "mse", "conventional"),
        }

    def test_another_row_as_ours(self):
        rows = _rows({("hall", 160): {"ours": (9, 0.5), "ours_tracked": (1, 0.99), "varifocal": (2, 0.9)}})
        assert q.ordering(rows, "ours_tracked")["best_both"] == 1 and q.ordering(rows)["best_both"] == 0


def test_invalid_config():
    with pytest.raises(ValueError, match="scenes"):
        q.QualityConfig(scenes=("nope",))
    with pytest.raises(ValueError, match="uncertainties_dpt"):
        q.QualityConfig(uncertainties_dpt=(-0.3,), tracker_accuracy_deg=(1.0,))
    with pytest.raises(ValueError, match="tracker_accuracy_deg"):
        q.QualityConfig(uncertainties_dpt=(0.3,))
    with pytest.raises(ValueError, match="foci"):
        q.QualityConfig(foci=("middle",))
    with pytest.raises(ValueError, match="rows"):
        q.QualityConfig(rows=("ours",))


def test_quick_windows_are_large():
    assert q.QualityConfig.quick().size.n_px >= 160 and q.QualityConfig.full().size.n_px == 1440
    names = {r.value for r in q.QualityConfig.quick().rows}
    assert {"ours", "ours_tracked", "varifocal", "static_lf", "conventional"} <= names
    assert set(q.QualityConfig.quick_small().rows) == set(q.Row)  # the clamped rows at the second size


def test_markdown_layout_with_window_sizes():
    rows = [
        {
            "scene": "hall",
            "focus": f,
            "uncertainty_dpt": 0.3,
            "display": d,
            "window_px": n,
            "mse": 1.0,
            "ssim": 0.9,
            "psnr": 30.0,
            "flip": 0.1,
            "paper_mse": 2.0 if d == "ours" else None,
            "paper_ssim": 0.8 if d == "ours" else None,
        }
        for f in q.FOCI
        for d in ("ours", "ours_tracked", "varifocal")
        for n in (160, 64)
    ]
    md = q.markdown_table(rows).splitlines()
    assert len(md) == 2 + 3 * 2
    assert md[2].startswith("| 0.3 dpt | (a) hall | Ours | 160 px | 1.00 (2.00)")
    assert md[3].startswith("| 0.3 dpt | (a) hall | Ours | 64 px |")
    assert "Ours, tracked" in md[4]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    config = q.QualityConfig(
        scenes=("candle",),
        uncertainties_dpt=(0.3,),
        tracker_accuracy_deg=(1.0,),
        foci=("front", "back"),
        size=TINY,
        gaze_px=24,
        reference_iterations=100,
    )
    return q.table1(None, config, workers=1, cache_dir=tmp_path_factory.mktemp("cache"), progress=False)


class TestTable1:
    def test_convergence_block(self, sweep):
        """The fits are certified: at least 5 (and 10 %) checked against the reference optimum, and
        the verdict says when one is more than 1 % above it."""
        cv = sweep["convergence"]
        assert cv["solver"] == "ntf" and cv["cases"] >= cv["checked"] >= min(5, cv["cases"]) > 0
        assert cv["checked"] >= 0.1 * cv["cases"]
        assert cv["max_gap"] >= cv["median_gap"] >= -1e-6
        assert (sweep["verdict"] is None) == (cv["max_gap"] <= 0.01)

    def test_every_cell_has_every_row(self, sweep):
        cells = {}
        for r in sweep["rows"]:
            cells.setdefault((r["scene"], r["focus"], r["uncertainty_dpt"]), set()).add(r["display"])
        assert len(cells) == 2 and all(v == {row.value for row in q.Row} for v in cells.values())

    def test_row_fields(self, sweep):
        keys = {
            "scene",
            "focus",
            "uncertainty_dpt",
            "display",
            "mse",
            "ssim",
            "psnr",
            "flip",
            "window_px",
            "inside",
        }
        for r in sweep["rows"]:
            assert keys <= set(r) and r["window_px"] == TINY.n_px
            assert all(math.isfinite(r[k]) for k in ("mse", "ssim", "flip"))
            assert len(r["per_offset"]["mse"]) == (1 if r["display"] in ("static_lf", "conventional") else 3)
            assert r["mse"] == pytest.approx(sum(r["per_offset"]["mse"]) / len(r["per_offset"]["mse"]))
            assert ("accuracy_deg" in r) == r["display"].startswith("ours_tracked")
        ours = [r for r in sweep["rows"] if r["display"] == "ours"]
        assert all(r["paper_mse"] is not None for r in ours)
        assert set(sweep["ordering"]) == {"ours", "ours_tracked", "ours_clamped", "ours_tracked_clamped"}
        json.dumps(sweep)

    def test_clamped_volumes_are_smaller(self, sweep):
        by = {(r["focus"], r["display"]): r for r in sweep["rows"]}
        for f in ("front", "back"):
            assert by[(f, "ours_clamped")]["volume_dpt"] <= by[(f, "ours")]["volume_dpt"] + 1e-9
            assert (
                by[(f, "ours_tracked_clamped")]["volume_dpt"] <= by[(f, "ours_tracked")]["volume_dpt"] + 1e-9
            )


def test_cli_json(tmp_path, monkeypatch):
    from gazelayer.cli import main

    tiny = q.QualityConfig(
        scenes=("shelf",),
        uncertainties_dpt=(0.3,),
        tracker_accuracy_deg=(1.0,),
        foci=("front",),
        size=TINY,
        gaze_px=24,
        reference_iterations=100,
    )
    monkeypatch.setattr(q.QualityConfig, "tiny", staticmethod(lambda: tiny))
    out = tmp_path / "q.json"
    assert main(["evaluate", "quality", "--tiny", "--json", str(out), "--cache", str(tmp_path / "c")]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["display"] for r in rows} == {
        "ours",
        "ours_tracked",
        "ours_clamped",
        "ours_tracked_clamped",
        "varifocal",
        "static_lf",
        "conventional",
    }
    assert all(
        {"scene", "focus", "uncertainty_dpt", "display", "mse", "ssim", "window_px"} <= set(r) for r in rows
    )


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


@pytest.fixture(scope="module")
def curves():
    """Fig. 10 on a 16-px window at the converged budget (the accelerated NTF to the certified
    tolerance), one volume, the true focus on its back layer (offset +h), at its centre and on the
    front layer (offset -h)."""
    from gazelayer.evaluate import convergence

    size = StudySize(n_px=16, ntf_iterations=convergence.CONVERGED_ITERATIONS, max_views_side=3, n_offsets=3)
    return pictures.offset_curves(None, "candle", 1.0, (0.15,), (-0.15, 0.0, 0.15), size, progress=False)


class TestFig10:
    def test_converged_budget_passes_its_certificate(self, curves):
        """Must hold (issue 26): on a small case, the study's converged budget is within 1 % of the
        reference optimum on every checked fit, and the verdict says so."""
        cv = curves["convergence"]
        assert curves["solver"] == "ntf" and cv["cases"] == 3 and cv["checked"] == 3
        assert cv["max_gap"] <= 0.01 and cv["converged"] and curves["verdict"] is None

    def test_single_slice_ceiling(self, curves):
        """The ceiling is the most the plan's layers show the eye: with the true focus on the back
        layer the back pattern alone shows that slice (front transparent), so the ceiling is near
        exact; and nowhere is ours, fitted to the whole volume, clearly above it."""
        (c,) = curves["curves"]
        top = c["ceiling"]["psnr"]
        assert all(t is not None for t in top) and len(top) == 3
        assert top[2] >= 40.0  # offset +h: true focus = the back layer
        assert all(t >= p - 0.1 for t, p in zip(top, c["psnr"]))
        json.dumps(curves)
