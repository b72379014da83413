"""The contrast study's mechanics (Fig. 8): the grating and its measure, the budgets' arithmetic, the
robust threshold rule on curves whose answer is known, and one tiny study's bookkeeping. No test
compares a study's output with the paper's numbers: the report does that."""

import dataclasses
import json
import math

import pytest
import torch

from gazelayer import planner
from gazelayer.displays import DisplayKind
from gazelayer.evaluate import contrast as c
from gazelayer.evaluate.setup import spec_to_dict
from gazelayer.focus import ModeThresholds, ViewVolume
from gazelayer.optics import prototype

PITCH = prototype().back.pitch_rad
TINY = c.ContrastConfig(
    sigmas_dpt=(0.03, 0.1, 0.25),
    cpd=(4.0, 10.0),
    n_offsets=3,
    width_px=24,
    rows=2,
    ntf_iterations=4,
    max_views_side=5,
    budget_multiples=(1.0, 3.0, 9.0),
    probe_px=None,
    cost_repeats=1,
    converged_iterations=12,  # the bookkeeping only; TestCertified runs the certified settings
    reference_iterations=100,
)


class TestGrating:
    def test_michelson_of_the_grating(self):
        s = c.grating_scene(2.0, 1.0, 64, PITCH)
        assert s.color.shape == (3, 8, 64) and float(s.depth_dpt.unique()) == 1.0
        assert c.michelson(s.color) == pytest.approx(0.8, abs=0.01)

    def test_michelson_of_flat_is_zero(self):
        assert c.michelson(torch.full((3, 4, 16), 0.3)) == 0.0

    def test_invalid(self):
        nyquist = 0.5 / math.degrees(PITCH)
        with pytest.raises(ValueError, match="cpd"):
            c.grating_scene(nyquist + 0.1, 1.0, 64, PITCH)
        with pytest.raises(ValueError, match="amplitude"):
            c.grating_scene(2.0, 1.0, 64, PITCH, mean=0.5, amplitude=0.6)
        with pytest.raises(ValueError, match="image"):
            c.michelson(torch.ones(4, 4))


class TestConfig:
    def test_invalid(self):
        with pytest.raises(ValueError, match="sigmas_dpt"):
            c.ContrastConfig(sigmas_dpt=(0.1, 0.05))
        with pytest.raises(ValueError, match="budget_multiples"):
            c.ContrastConfig(budget_multiples=(0.5, 2.0))
        with pytest.raises(ValueError, match="budgets_ms"):
            c.ContrastConfig(budgets_ms=(-1.0,))
        with pytest.raises(ValueError, match="n_offsets"):
            c.ContrastConfig(n_offsets=0)

    def test_quick_samples_as_the_paper(self):
        q = c.ContrastConfig.quick()
        assert q.n_offsets >= 7 and len(q.budget_multiples) + 1 >= 4 and q.budget_multiples[0] == 1.0


class TestBudgets:
    COSTS = {
        "varifocal_ms": 1.0,
        "panel_aligned_ms": [10.0, 12.0, 14.0, 16.0, 18.0],
        "layered_ms": [20.0, 25.0, 30.0, 35.0],
    }

    def test_iterations_within(self):
        assert c.iterations_within(self.COSTS, 0.5, 50) == {
            "varifocal": False,
            "panel_aligned": None,
            "layered": None,
        }
        assert c.iterations_within(self.COSTS, 9.0, 50) == {
            "varifocal": True,
            "panel_aligned": None,
            "layered": None,
        }
        assert c.iterations_within(self.COSTS, 15.0, 50) == {
            "varifocal": True,
            "panel_aligned": 2,
            "layered": None,
        }
        # beyond the measured steps: 2 ms per further iteration (the last two steps' mean)
        got = c.iterations_within(self.COSTS, 27.0, 50)
        assert got["panel_aligned"] == 8 and got["layered"] == 2
        assert c.iterations_within(self.COSTS, 1e6, 6) == {
            "varifocal": True,
            "panel_aligned": 6,
            "layered": 6,
        }

    def test_monotone_costs_is_a_running_maximum(self):
        a = {"varifocal_ms": 2.0, "panel_aligned_ms": [5.0, 7.0], "layered_ms": [9.0, 12.0]}
        b = {"varifocal_ms": 1.0, "panel_aligned_ms": [6.0, 6.5], "layered_ms": [8.0, 20.0]}
        out = c.monotone_costs([a, b])
        assert out[0] == a
        assert out[1] == {"varifocal_ms": 2.0, "panel_aligned_ms": [6.0, 7.0], "layered_ms": [9.0, 20.0]}
        assert b["varifocal_ms"] == 1.0  # arguments not modified

    def test_monotone_iterations_is_a_running_minimum(self):
        aff = [
            {"varifocal": True, "panel_aligned": 8, "layered": 5},
            {"varifocal": False, "panel_aligned": 9, "layered": None},
            {"varifocal": True, "panel_aligned": 7, "layered": 2},
        ]
        assert c.monotone_iterations(aff) == [
            {"varifocal": True, "panel_aligned": 8, "layered": 5},
            {"varifocal": False, "panel_aligned": 8, "layered": None},
            {"varifocal": False, "panel_aligned": 7, "layered": None},
        ]
        assert aff[1]["panel_aligned"] == 9  # arguments not modified

    def test_max_rise(self):
        assert c.max_rise([0.9, 0.8, 0.8, 0.5]) == 0.0
        assert c.max_rise([0.9, 0.5, 0.7, 0.6]) == pytest.approx(0.2)
        assert c.max_rise([None, 0.5, None, 0.55]) == pytest.approx(0.05)


class TestPolicyThresholds:
    S = [0.02, 0.05, 0.08, 0.11, 0.15, 0.25, 0.4]

    @staticmethod
    def _lines(s, v_cross, p_cross):
        """Varifocal falls steeply, panel-aligned moderately, layered slowly: v meets p at v_cross,
        p meets l at p_cross (exactly, the curves being linear)."""
        v = [1.0 - 4.0 * (x - v_cross) - 0.6 for x in s]
        p = [1.0 - 1.0 * (x - v_cross) - 0.6 for x in s]
        l = [pi - 0.5 * (p_cross - x) for x, pi in zip(s, p)]
        return v, p, l

    def test_clean_crossings(self):
        v, p, l = self._lines(self.S, 0.07, 0.2)
        t1, t2, notes = c.policy_thresholds(self.S, v, p, l)
        assert t1 == pytest.approx(0.07, abs=1e-3) and t2 == pytest.approx(0.2, abs=1e-3) and notes == []

    def test_a_noisy_crossing_does_not_move_it(self):
        v, p, l = self._lines(self.S, 0.07, 0.2)
        v[4] = p[4] + 0.002  # varifocal pokes above the others at 0.15 dpt: two more crossings
        assert len(c.crossings(self.S, v, [max(a, b) for a, b in zip(p, l)])) == 3
        t1, _, _ = c.policy_thresholds(self.S, v, p, l)
        assert t1 == pytest.approx(0.07, abs=1e-3)

    def test_unaffordable_mode_is_never_chosen(self):
        v, p, l = self._lines(self.S, 0.07, 0.2)
        l = [x if s < 0.1 else None for x, s in zip(l, self.S)]
        t1, t2, notes = c.policy_thresholds(self.S, v, p, l)
        assert t1 == pytest.approx(0.07, abs=1e-3) and t2 == pytest.approx(self.S[-1])
        assert any("largest sigma" in n for n in notes)

    def test_no_panel_aligned_range(self):
        v, p, _ = self._lines(self.S, 0.07, 0.2)
        l = [pi + 0.05 for pi in p]
        t1, t2, notes = c.policy_thresholds(self.S, v, p, l)
        assert t1 == t2 and any("no panel-aligned range" in n for n in notes)
        th = c.budget_thresholds(self.S, {"ours_varifocal": v, "ours_panel_aligned": p, "ours_layered": l})
        assert th["thresholds_dpt"]["panel_aligned"] is None and th["thresholds_dpt"]["varifocal"] is not None

    def test_ties_go_to_the_cheaper_mode(self):
        ones = [1.0] * len(self.S)
        t1, _, notes = c.policy_thresholds(self.S, ones, ones, ones)
        assert t1 == self.S[-1] and any("whole sampled range" in n for n in notes)

    def test_errors(self):
        with pytest.raises(ValueError, match="same length"):
            c.policy_thresholds(self.S[:3], [1.0] * 3, [1.0] * 3, [1.0] * 2)
        with pytest.raises(ValueError, match="ascending"):
            c.policy_thresholds([0.1, 0.05], [1, 1], [1, 1], [1, 1])


def _case(kind, sigma, offset, config=TINY, cpd=(8.0,)):
    return {
        "kind": kind,
        "sigma_dpt": sigma,
        "offset_dpt": offset,
        "true_dpt": 1.5,
        "cpd": list(cpd),
        "width_px": 32,
        "rows": 2,
        "spec": spec_to_dict(prototype()),
        "run": config.run_settings(),
    }


class TestContrastCase:
    def test_varifocal_at_the_true_focus_is_exact(self):
        r = c.contrast_case(_case("ours_varifocal", 0.1, 0.0))
        assert r["per_cpd"][0] == [pytest.approx(1.0, abs=1e-5)] and r["mode"] == "varifocal"

    def test_defocus_loses_contrast_and_more_at_high_frequency(self):
        r = c.contrast_case(_case("varifocal", 0.1, 0.15, cpd=(2.0, 8.0)))
        assert 0 <= r["per_cpd"][1][0] < r["per_cpd"][0][0] < 1

    def test_every_step_is_recorded_as_a_separate_shorter_run_gives_it(self):
        """The contrast after k refinement iterations, read from one long run, equals that of a run
        stopped at k (what a budget of k iterations would show)."""
        long = c.contrast_case(_case("ours_panel_aligned", 0.1, 0.05))
        assert long["iterations"][0] == list(range(len(long["iterations"][0])))  # closed form, then 1, 2, ...
        short_cfg = dataclasses.replace(TINY, ntf_iterations=2)
        short = c.contrast_case(_case("ours_panel_aligned", 0.1, 0.05, short_cfg))
        assert short["iterations"][0] == [0, 1, 2]
        assert short["per_cpd"][0][-1] == pytest.approx(long["per_cpd"][0][2], abs=1e-6)

    def test_layered_starts_after_one_iteration(self):
        r = c.contrast_case(_case("ours_layered", 0.2, 0.0))
        assert r["iterations"][0][0] == 1 and r["mode"] == "layered"


@pytest.fixture(scope="module")
def study():
    return c.contrast_study(None, TINY, kinds=[DisplayKind.CONVENTIONAL], workers=1, progress=False)


class TestStudy:
    def test_budgets(self, study):
        b = study["budgets"]
        assert len(b) == 8 and [x["converged"] for x in b] == [False] * 7 + [True]
        assert [x["solver"] for x in b] == ["paper"] * 3 + ["ntf"] * 3 + ["paper", "ntf"]
        assert [x["to_tolerance"] for x in b] == [False] * 6 + [True, True]
        assert [x["multiple"] for x in b[:3]] == [1.0, 3.0, 9.0] == [x["multiple"] for x in b[3:6]]
        assert b[0]["budget_ms"] == pytest.approx(study["closed_form_ms"])
        # the runs to the end carry their certificates' summary; the fixed budgets claim none
        for x in b[6:]:
            cv = x["convergence"]
            assert cv["solver"] == x["solver"] and cv["cases"] >= cv["checked"] >= min(5, cv["cases"])
            assert cv["checked"] >= 0.1 * cv["cases"] and cv["max_gap"] >= cv["median_gap"] >= -1e-6
            assert (x["verdict"] is None) == cv["converged"]
        assert all("convergence" not in x for x in b[:6])
        assert study["convergence"] == b[-1]["convergence"]
        # at 1x the closed form itself is affordable at every sigma, with no refinement left over
        assert all(k is not None for k in b[0]["iterations"]["panel_aligned"])
        for x in b:
            assert set(x["thresholds_dpt"]) == {"varifocal", "panel_aligned"}
            for name in ("varifocal", "panel_aligned"):  # a threshold is given or its absence explained
                assert x["thresholds_dpt"][name] is not None or x["threshold_notes"]

    @pytest.mark.parametrize("first", [0, 3])
    def test_iterations_grow_with_the_budget_and_fall_with_sigma(self, study, first):
        fixed = study["budgets"][first : first + 3]
        for mode in ("panel_aligned", "layered"):
            for lo, hi in zip(fixed, fixed[1:]):
                for a, b in zip(lo["iterations"][mode], hi["iterations"][mode]):
                    assert a is None or (b is not None and b >= a)
            for x in fixed:
                ks = [(-1 if k is None else k) for k in x["iterations"][mode]]
                assert ks == sorted(ks, reverse=True)

    def test_costs_are_monotone_and_recorded(self, study):
        costs = study["costs"]
        assert [x["sigma_dpt"] for x in costs] == list(TINY.sigmas_dpt)
        for key in ("panel_aligned_ms", "layered_ms"):
            for a, b in zip(costs, costs[1:]):
                assert all(y >= x for x, y in zip(a[key], b[key]))
        assert len(study["measured_costs"]) == len(costs)

    def test_ours_follows_the_policy(self, study):
        for b in study["budgets"]:
            curves = {x["display"]: x["relative_contrast"] for x in b["curves"]}
            t1, t2 = b["policy_dpt"]
            for i, s in enumerate(TINY.sigmas_dpt):
                mode = c._policy(TINY.sigmas_dpt, t1, t2)(s)
                assert curves["ours"][i] == curves[c.FORCED[mode].value][i]

    def test_curves_per_frequency_and_unaffordable_modes(self, study):
        for b in study["budgets"]:
            for x in b["curves"]:
                assert set(x["per_cpd"]) == {"4", "10"}
                for i, v in enumerate(x["relative_contrast"]):
                    per = [x["per_cpd"][f][i] for f in ("4", "10")]
                    assert (v is None) == (None in per)
                    if v is not None:
                        assert v == pytest.approx(sum(per) / 2)
            lay = next(x for x in b["curves"] if x["display"] == "ours_layered")["relative_contrast"]
            assert [v is None for v in lay] == [k is None for k in b["iterations"]["layered"]]
        assert {v["variant"] for v in study["budgets"][0]["sensitivity"]} == {
            "without 4 cpd",
            "without 10 cpd",
            "every other offset (2 of 3)",
        }

    def test_json_and_monotone_report(self, study):
        json.dumps(study)
        rising = study["monotone"]["rising_curves"]
        assert all(r["max_rise"] > study["monotone"]["tolerance"] for r in rising)
        assert study["thresholds_dpt"] == study["budgets"][-1]["thresholds_dpt"]


def test_derived_thresholds_is_cached_and_checked(monkeypatch):
    calls = []

    def fake_study(display, config, **kw):
        calls.append(config.budgets_ms)
        return {
            "budgets": [
                {
                    "budget_ms": 5.0,
                    "thresholds_dpt": {"varifocal": 0.07, "panel_aligned": 0.12},
                    "threshold_notes": [],
                }
            ]
        }

    monkeypatch.setattr(c, "contrast_study", fake_study)
    c._derived.cache_clear()
    a = c.derived_thresholds(prototype(), budget_ms=5.0, config=TINY)
    b = c.derived_thresholds(prototype(), budget_ms=5.0, config=TINY)
    assert a == b == ModeThresholds(0.07, 0.12) and calls == [(5.0,)]
    c._derived.cache_clear()
    with pytest.raises(ValueError, match="DisplaySpec"):
        c.derived_thresholds("prototype")
    with pytest.raises(ValueError, match="budget_ms"):
        c.derived_thresholds(prototype(), budget_ms=-3.0)


def test_derived_thresholds_explains_a_missing_threshold(monkeypatch):
    def fake_study(display, config, **kw):
        b = {
            "budget_ms": 9.0,
            "thresholds_dpt": {"varifocal": 0.06, "panel_aligned": None},
            "threshold_notes": ["no panel-aligned range: x"],
        }
        return {"budgets": [b]}

    monkeypatch.setattr(c, "contrast_study", fake_study)
    c._derived.cache_clear()
    with pytest.raises(ValueError, match="no panel-aligned range"):
        c.derived_thresholds(prototype(), config=TINY)
    c._derived.cache_clear()


def test_cli_json(tmp_path, monkeypatch):
    from gazelayer.cli import main

    small = dataclasses.replace(TINY, sigmas_dpt=(0.05, 0.2), cpd=(6.0,), n_offsets=1, ntf_iterations=2)
    monkeypatch.setattr(c.ContrastConfig, "tiny", staticmethod(lambda: small))
    out = tmp_path / "c.json"
    assert main(["evaluate", "contrast", "--tiny", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert len(data["budgets"]) >= 4 and {"budget_ms", "thresholds_dpt", "curves", "solver"} <= set(
        data["budgets"][0]
    )
    assert {"cases", "checked", "max_gap", "median_gap", "reference"} <= set(data["convergence"])
    assert set(data["thresholds_dpt"]) == {"varifocal", "panel_aligned"}


def test_steps_of_the_planner_are_what_the_case_measures():
    """The case's forced panel-aligned run is the planner's: its first step is the closed form."""
    spec = prototype().window(32)
    plan = planner.Planner(spec, dataclasses.replace(TINY.planner_config(), mode=c._MODE[c.FORCED[1]])).plan(
        planner.Target(1.5, ViewVolume.around(1.5, 0.1))
    )
    first = next(planner.steps(plan, c.grating_scene(8.0, 1.5, 32, PITCH, rows=2)))
    assert first.ntf_iterations == 0 and plan.stack_dpt.numel() == 2


def test_score_does_not_reward_overshoot():
    assert c.score(1.0) == 1.0 and c.score(0.9) == pytest.approx(0.9)
    assert c.score(1.05) == pytest.approx(0.95) == c.score(0.95)


def test_the_overshoot_rule_is_what_the_curves_use(study):
    last = study["budgets"][-1]
    assert last["overshoot"]["rule"] == "1 - |1 - c|"
    assert all(v is None or v <= 1.0 for x in last["curves"] for v in x["relative_contrast"])
    assert set(last["overshoot"]["raw_thresholds_dpt"]) == {"varifocal", "panel_aligned"}


class TestCertified:
    """On small cases the studies' converged budget passes its own certificate (issue 26)."""

    CONFIG = dataclasses.replace(
        TINY, sigmas_dpt=(0.1, 0.25), cpd=(4.0,), width_px=16, rows=1, n_offsets=3, solvers=("ntf",),
        budget_multiples=(1.0,), converged_iterations=c.convergence.CONVERGED_ITERATIONS, reference_iterations=300,
    )  # fmt: skip

    def test_the_converged_budget_is_within_one_percent(self):
        res = c.contrast_study(None, self.CONFIG, kinds=[], workers=1, progress=False)
        cv = res["convergence"]
        # 2 sigmas x 3 offsets x 2 two-layer modes x 1 frequency fits, at least 5 checked
        assert cv["cases"] == 12 and cv["checked"] >= 5 and cv["solver"] == "ntf"
        assert cv["max_gap"] <= 0.01 and cv["converged"] and res["verdict"] is None

    def test_an_early_stop_is_reported_as_not_converged(self):
        early = dataclasses.replace(self.CONFIG, converged_iterations=2)
        res = c.contrast_study(None, early, kinds=[], workers=1, progress=False)
        assert res["convergence"]["max_gap"] > 0.01 and "NOT CONVERGED" in res["verdict"]


class TestThresholdOption:
    """``--thresholds paper|derived`` (demo, simulate, run, focus)."""

    @staticmethod
    def _args(*argv):
        import argparse

        from gazelayer.cli import options

        p = argparse.ArgumentParser()
        options.add_mode_thresholds(p)
        return options, p.parse_args(list(argv))

    def test_paper_and_derived(self):
        options, args = self._args()
        assert options.mode_thresholds(args) == ModeThresholds(0.08, 0.125)
        options, args = self._args("--thresholds", "derived")
        assert options.mode_thresholds(args, derive=lambda: ModeThresholds(0.05, 0.2)) == ModeThresholds(
            0.05, 0.2
        )

    def test_refusals(self):
        from gazelayer.errors import InputError

        options, args = self._args("--thresholds", "derived", "--varifocal-below-dpt", "0.1")
        with pytest.raises(InputError, match="explicit"):
            options.mode_thresholds(args, derive=lambda: ModeThresholds())
        options, args = self._args("--thresholds", "derived")
        with pytest.raises(InputError, match="not available"):
            options.mode_thresholds(args)

    def test_no_band_is_bad_input_naming_why(self, monkeypatch):
        from gazelayer.cli import _case
        from gazelayer.errors import InputError

        def none(display, **kw):
            raise ValueError("cannot derive mode thresholds for this display: no panel-aligned range")

        monkeypatch.setattr(c, "derived_thresholds", none)
        with pytest.raises(InputError, match="no panel-aligned range"):
            _case.derived_thresholds()

    def test_demo_uses_the_derived_thresholds(self, monkeypatch, tmp_path):
        from gazelayer.cli import _case, main

        seen = {}
        real = _case.run_case

        def spy(*a, **kw):
            seen["thresholds"] = kw["thresholds"]
            return real(*a, **kw)

        monkeypatch.setattr(c, "derived_thresholds", lambda display, **kw: ModeThresholds(0.01, 0.02))
        monkeypatch.setattr(_case, "run_case", spy)
        argv = [
            "demo",
            "--size",
            "32",
            "--max-iterations",
            "1",
            "--thresholds",
            "derived",
            "--out",
            str(tmp_path),
        ]
        assert main(argv) == 0 and seen["thresholds"] == ModeThresholds(0.01, 0.02)
