"""Time beside memory (issue 30, ``gazelayer.time_cost``): the limit, the per-machine throughput
cache (where it lives, its key, its invalidation), the models' counts, and the API's arguments
that drive the work refused before it starts. No test asserts a speed: the estimates' accuracy is
``benchmarks/bench_time_estimates.py``'s table."""

from __future__ import annotations

import dataclasses
import json
import math
import time

import pytest
import torch

from gazelayer import cost, optics, render, scene, time_cost
from gazelayer.errors import CostError


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(time_cost.CACHE_DIR_ENV, str(tmp_path))
    time_cost._cached.cache_clear()
    yield tmp_path / "throughput.json"
    time_cost._cached.cache_clear()


FAKE = time_cost.Throughput(1e-9, 1e-9, 1e-6)


class TestTheLimit:
    def test_parse_seconds(self):
        assert time_cost.parse_seconds("60") == 60.0
        assert time_cost.parse_seconds("none") is None and time_cost.parse_seconds("inf") is None
        for bad in ("0", "-1", "nan", "abc", ""):
            with pytest.raises(ValueError, match="positive number of seconds"):
                time_cost.parse_seconds(bad)

    def test_default_and_environment(self, monkeypatch):
        monkeypatch.delenv(time_cost.MAX_SECONDS_ENV, raising=False)
        assert time_cost.default_max_seconds() == time_cost.DEFAULT_MAX_SECONDS
        monkeypatch.setenv(time_cost.MAX_SECONDS_ENV, "none")
        assert time_cost.default_max_seconds() is None
        monkeypatch.setenv(time_cost.MAX_SECONDS_ENV, "x")
        with pytest.raises(ValueError, match=r"\$GAZELAYER_MAX_SECONDS"):
            time_cost.default_max_seconds()

    def test_check_names_the_counts(self, monkeypatch):
        monkeypatch.setenv(time_cost.MAX_SECONDS_ENV, "10")
        est = time_cost.Seconds("render", 3600.0, {"slices": 200, "depth_layers": 14}, "Fewer are faster.")
        with pytest.raises(
            CostError,
            match=r"render: would take about 1 h \(slices 200, depth layers 14\), more than the limit of 10 s\. Fewer are faster\.",
        ):
            time_cost.check_seconds(est)
        assert time_cost.check_seconds(est, 4000) is est
        monkeypatch.setenv(time_cost.MAX_SECONDS_ENV, "none")
        assert time_cost.check_seconds(est) is est

    def test_sums_keep_the_longest_parts_counts_first(self):
        a = time_cost.Seconds("a", 1.0, {"slices": 1})
        b = time_cost.Seconds("b", 5.0, {"slices": 40, "iterations": 20})
        total = time_cost.Seconds.total("case", [a, b])
        assert total.seconds == 6.0 and list(total.counts.items())[0] == ("slices", 40)
        assert a.times(3, "fixations").seconds == 3.0 and a.times(3, "fixations").counts["fixations"] == 3


class TestTheCache:
    def test_measured_once_then_read_from_the_file(self, cache, monkeypatch):
        calls = []
        now = dataclasses.replace(FAKE, measured_at=time.time())
        monkeypatch.setattr(time_cost, "measure", lambda d="cpu": calls.append(d) or now)
        t = time_cost.throughput()
        assert calls == ["cpu"] and t == now
        entries = json.loads(cache.read_text())
        assert time_cost.machine_key() in entries
        time_cost._cached.cache_clear()  # a new process: reads the file, measures nothing
        monkeypatch.setattr(time_cost, "measure", lambda d="cpu": pytest.fail("measured again"))
        assert time_cost.throughput().fft_s == FAKE.fft_s

    def test_stale_or_foreign_entries_are_measured_again(self, cache, monkeypatch):
        key = time_cost.machine_key()
        old = {**FAKE.__dict__, "measured_at": time.time() - time_cost.MAX_AGE_S - 1}
        cache.write_text(json.dumps({key: old, "other-machine": FAKE.__dict__}))
        fresh = time_cost.Throughput(2e-9, 2e-9, 2e-6)
        monkeypatch.setattr(time_cost, "measure", lambda d="cpu": fresh)
        assert time_cost.throughput().fft_s == 2e-9
        assert "other-machine" in json.loads(cache.read_text())  # other machines' entries are kept
        cache.write_text("not json")
        time_cost._cached.cache_clear()
        assert time_cost.throughput().fft_s == 2e-9

    def test_the_key_follows_threads_and_device(self):
        key = time_cost.machine_key()
        assert time_cost.machine_key("cuda") != key
        n = torch.get_num_threads()
        try:
            torch.set_num_threads(n + 1)
            assert time_cost.machine_key() != key
        finally:
            torch.set_num_threads(n)

    def test_a_composite_operation(self, cache):
        calls = []
        assert time_cost.op_seconds("capture", lambda: calls.append(1)) > 0
        assert time_cost.op_seconds("capture", lambda: pytest.fail("measured again")) > 0
        assert calls == [1]

    def test_a_real_measurement_is_positive_and_finite(self, cache):
        t = time_cost.measure()
        assert all(math.isfinite(v) and v > 0 for v in (t.fft_s, t.pointwise_s, t.scene_s_per_px))


class TestModels:
    def test_the_focal_stack_grows_with_its_slices_and_uses_the_occupied_layers(self):
        sc = scene.builtin("candle", 32)
        eye = optics.EyeModel()
        args = ((32, 32), sc.depth_range_dpt)
        one = time_cost.focal_stack_seconds(*args, [1.0], sc.pitch_rad, eye, depth_dpt=sc.depth_dpt, t=FAKE)
        many = time_cost.focal_stack_seconds(
            *args, [0.5, 1.0, 2.0, 3.0], sc.pitch_rad, eye, depth_dpt=sc.depth_dpt, t=FAKE
        )
        assert 0 < one.seconds < many.seconds and many.counts["slices"] == 4
        bins = render._layers(sc.depth_dpt, cost.depth_bin_dpt(sc.pitch_rad, eye.pupil_m, 0.5))[1]
        assert one.counts["depth_layers"] == len(bins)  # the renderer's own layers
        bound = time_cost.focal_stack_seconds(*args, [1.0], sc.pitch_rad, eye, t=FAKE)
        assert bound.counts["depth_layers"] >= len(bins)

    def test_a_huge_range_is_sampled_not_looped(self):
        eye = optics.EyeModel()
        est = time_cost.focal_stack_seconds((64, 64), (0.0, 2000.0), [1.0], 1e-4, eye, t=FAKE)
        bins = cost.depth_layer_count(0.0, 2000.0, cost.depth_bin_dpt(1e-4, eye.pupil_m, 0.5))
        assert est.counts["depth_layers"] == bins > 10**5  # counted, from a sample of the bins
        small = time_cost.focal_stack_seconds((64, 64), (0.0, 2.0), [1.0], 1e-4, eye, t=FAKE)
        assert est.seconds > 1000 * small.seconds

    def test_ntf_is_its_iterations_of_the_forward_model(self):
        from gazelayer import layers

        g = layers.LayerGeometry(2.0, 0.5, 0.05)
        model = layers.StackModel.plan(g, (16, 16), (32, 32), [1.0, 1.5]).cost()
        one = time_cost.forward_seconds(model, t=FAKE)
        ntf = time_cost.ntf_seconds(model, 10, t=FAKE)
        assert ntf.seconds == pytest.approx(10 * 6 * time_cost.FACTORS["ntf_iteration"] * one.seconds)
        assert ntf.counts["iterations"] == 10 and ntf.counts["pupil_views"] == model.counts["pupil_views"]


class TestTheAPIRefusesBeforeTheWork:
    def test_perceive_with_ten_thousand_cells_a_side(self):
        from gazelayer import layers

        g = layers.LayerGeometry(2.0, 0.5, 0.1)
        with pytest.raises(CostError, match="pupil views 7856"):  # counted by a bound, not built
            layers.perceive(torch.rand(3, 16, 16), torch.rand(3, 32, 32), g, 1.0, n_side=10000)

    def test_stack_depths_with_a_tiny_spacing(self):
        with pytest.raises(CostError, match=r"focus distances: needs about .*slices 1500000000001"):
            render.stack_depths(2.0, 0.5, 1e-12)
        assert len(render.stack_depths(2.0, 0.5, 0.1)) == 16

    def test_ntf_with_a_huge_front(self):
        from gazelayer import decompose, layers

        g = layers.LayerGeometry(2.0, 0.5, 0.05)
        with pytest.raises(CostError, match=r"NTF( \+ [a-z ]+)*: needs about .*front px 100000x100000"):
            decompose.ntf(
                torch.rand(2, 3, 32, 32), torch.tensor([1.0, 2.0]), torch.tensor([0.5, 0.5]), g, 100000
            )

    def test_a_focal_stack_of_ten_thousand_distances_under_a_limit(self, monkeypatch):
        monkeypatch.setenv(time_cost.MAX_SECONDS_ENV, "1")
        sc = scene.builtin("candle", 32)
        with pytest.raises(CostError, match=r"focal stack: would take about .*slices 10000"):
            render.focal_stack(sc, [0.5 + 1e-4 * i for i in range(10000)])
