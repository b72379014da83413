"""The cost model (issue 18, item 1): limits, sizes, messages."""

from __future__ import annotations

import pytest

from gazelayer import cost
from gazelayer.cli import main
from gazelayer.errors import CostError, InputError
from gazelayer.optics import EyeModel


class TestSizes:
    @pytest.mark.parametrize(
        "text, n",
        [("8G", 8 * 2**30), ("512M", 512 * 2**20), ("1.5g", int(1.5 * 2**30)), ("2GiB", 2 * 2**30),
         ("3000000", 3_000_000), ("64kb", 64 * 2**10), (4096, 4096), (" 1 T ", 2**40)],
    )  # fmt: skip
    def test_parse(self, text, n):
        assert cost.parse_bytes(text) == n

    @pytest.mark.parametrize("text", ["", "x", "-1G", "0", "nanG", "1e400", "8 GG", True, 0.5])
    def test_parse_refuses(self, text):
        with pytest.raises(ValueError, match="memory size"):
            cost.parse_bytes(text)

    def test_format(self):
        assert cost.format_bytes(8 * 2**30) == "8 GiB"
        assert cost.format_bytes(1.5e12) == "1.36 TiB"
        assert cost.format_bytes(100) == "100 B"


class TestCheck:
    def test_under_the_limit(self):
        c = cost.Cost("focal stack", 1000, {"depth_layers": 3})
        assert cost.check(c, 1000) is c

    def test_over_the_limit_names_the_drivers_and_the_limit(self):
        c = cost.Cost(
            "focal stack", 31 * 2**30, {"depth_layers": 28572, "blur_px": 14285.7}, "Lower the depth."
        )
        with pytest.raises(CostError) as e:
            cost.check(c, 8 * 2**30)
        msg = str(e.value)
        assert msg.startswith("focal stack: needs about 31 GiB (depth layers 28572, blur px 1.429e+04)")
        assert "more than the limit of 8 GiB. Lower the depth." in msg and "--max-memory" in msg
        assert isinstance(e.value, InputError) and isinstance(e.value, ValueError)

    def test_default_limit_from_the_environment(self, monkeypatch):
        monkeypatch.delenv(cost.MAX_MEMORY_ENV, raising=False)
        assert cost.default_max_bytes() == cost.DEFAULT_MAX_BYTES == 8 * 2**30
        monkeypatch.setenv(cost.MAX_MEMORY_ENV, "1M")
        assert cost.default_max_bytes() == 2**20
        with pytest.raises(CostError, match="limit of 1 MiB"):
            cost.check(cost.Cost("x", 2**21))
        monkeypatch.setenv(cost.MAX_MEMORY_ENV, "lots")
        with pytest.raises(ValueError, match="GAZELAYER_MAX_MEMORY"):
            cost.default_max_bytes()

    def test_sum_and_peak(self):
        a, b = cost.Cost("a", 10, {"x": 1}), cost.Cost("b", 5, {"x": 2, "y": 3})
        assert (a + b).bytes == 15 and (a + b).counts == {"x": 1, "y": 3}
        assert cost.Cost.peak(a, b) is a


class TestCommandLine:
    def test_max_memory_is_the_limit_of_the_command_and_restored(self, monkeypatch, capsys):
        import os

        monkeypatch.delenv(cost.MAX_MEMORY_ENV, raising=False)
        seen = {}

        def spy(args):
            seen["limit"] = cost.default_max_bytes()
            return 0

        import gazelayer.cli.focus as focus_cli

        monkeypatch.setattr(focus_cli, "_run", spy)
        assert main(["--max-memory", "3G", "focus"]) == 0
        assert seen["limit"] == 3 * 2**30
        assert cost.MAX_MEMORY_ENV not in os.environ  # main() leaves the environment as it was

    def test_bad_max_memory_is_one_line(self, capsys):
        with pytest.raises(SystemExit) as e:
            main(["--max-memory", "lots", "focus"])
        assert e.value.code == 2 and "--max-memory: a memory size must be like 8G" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# the estimates follow the implementation


class TestSameSizesAsTheWork:
    """The cost model's counts are the ones the renderer and the forward model use."""

    @pytest.mark.parametrize(
        "n, front, back, focus",
        [
            (64, 1.3, 1.0, [1.0, 1.1, 1.2, 1.3]),
            (48, 5.0, 0.8, [0.8, 2.0, 5.0, 9.0]),
            (32, 2.0, 2.0, [2.0, 0.5]),
        ],
    )
    def test_views_and_fourier_grid(self, n, front, back, focus):
        import torch

        from gazelayer import layers, optics

        d = optics.prototype().window(n)
        fr = d.front.n_px
        for cell_px in (None, 1.0):
            model = layers.StackModel.create(
                layers.LayerGeometry(front, back, d.fov_rad),
                (fr, fr),
                (n, n),
                torch.tensor(focus),
                cell_px=cell_px,
            )
            c = layers.StackModel.plan(
                layers.LayerGeometry(front, back, d.fov_rad), (fr, fr), (n, n), focus, cell_px=cell_px
            ).cost()
            assert c.counts["pupil_views"] == sum(model.n_views)
            assert c.counts["fft_px"] == max(model.sampler.grid.fft_hw)

    def test_depth_layers_and_blur(self):
        from gazelayer import render, scene

        sc = scene.builtin("hall", 64)
        focus = [0.5, 2.0, 6.0]
        c = cost.focal_stack_cost(sc.depth_dpt.shape, sc.depth_range_dpt, focus, sc.pitch_rad, EyeModel())
        _, used = render._layers(sc.depth_dpt, cost.depth_bin_dpt(sc.pitch_rad, EyeModel().pupil_m, 0.5))
        assert len(used) <= c.counts["depth_layers"] <= 2 * len(used) + 2
        largest = max(EyeModel().pupil_m * abs(d - f) / sc.pitch_rad for d, _, _ in used for f in focus)
        assert largest <= c.counts["blur_px"] <= largest * 1.05


# A call's peak memory, measured in a fresh process: the same call on a 16-px case first (so the
# libraries' first-use costs -- code pages, FFT plans, special functions -- are not counted), then
# the peak resident set is reset just before the call (/proc/self/clear_refs), so only the call's
# own allocations count.
_MEASURE = """
import json, re, sys, torch
torch.set_num_threads(1)
from gazelayer import cost, decompose, layers, optics, render, scene
def kb(field):
    return int(re.search(field + r":\\s+(\\d+)", open("/proc/self/status").read()).group(1)) * 1024
cfg = json.loads(sys.argv[1])
def case(n):
    if cfg["kind"] == "stack":
        sc = scene.builtin(cfg["scene"], n)
        est = cost.focal_stack_cost(
            sc.depth_dpt.shape, sc.depth_range_dpt, cfg["focus"], sc.pitch_rad, optics.EyeModel()
        )
        return est, lambda: render.focal_stack(sc, cfg["focus"])
    fr = n // 2
    d = optics.prototype().window(n)
    focus = torch.tensor(cfg["focus"], dtype=torch.float64) if "focus" in cfg else torch.linspace(
        cfg["back"], cfg["front"], cfg["slices"], dtype=torch.float64
    )
    stack, w = torch.rand(len(focus), 3, n, n), torch.full((len(focus),), 1 / len(focus))
    g = layers.LayerGeometry(cfg["front"], cfg["back"], d.fov_rad)
    est = decompose.fit_cost(g, (fr, fr), (n, n), focus.tolist(), decompose.NTFSettings.paper())
    return est, lambda: decompose.ntf(stack, focus, w, g, fr, decompose.NTFSettings.paper(1, 0.0))
case(16)[1]()
est, call = case(cfg["n"])
before = kb("VmRSS")
open("/proc/self/clear_refs", "w").write("5")
call()
print(json.dumps({"estimate": est.bytes, "peak": kb("VmHWM") - before}))
"""

MEASURED = {
    "focal stack, 4 slices": {"kind": "stack", "scene": "hall", "n": 128, "focus": [0.5, 1.0, 2.0, 3.0]},
    "NTF, layers 0.8 and 5 dpt": {"kind": "ntf", "n": 64, "front": 5.0, "back": 0.8, "slices": 12},
    # focus far beyond layers 0.3 dpt apart: slices in the frame that moves with one layer
    "NTF, relative frame": {
        "kind": "ntf",
        "n": 96,
        "front": 1.6,
        "back": 1.3,
        "focus": [0.1, 0.6, 1.45, 2.6, 4.5],
    },
}
MEASURED_SLOW = {
    "focal stack, 21 slices": {
        "kind": "stack",
        "scene": "shelf",
        "n": 160,
        "focus": [0.1 * i for i in range(21)],
    },
    "NTF, layers 1 and 2 dpt": {"kind": "ntf", "n": 128, "front": 2.0, "back": 1.0, "slices": 11},
    "NTF, layers 0.8 and 5 dpt, 43 slices": {
        "kind": "ntf",
        "n": 128,
        "front": 5.0,
        "back": 0.8,
        "slices": 43,
    },
}


def test_estimates_bound_the_measured_peak():
    """Each estimate is at least the call's peak memory and at most about twice it."""
    _measure(MEASURED)


@pytest.mark.slow
def test_estimates_bound_the_measured_peak_larger():
    _measure(MEASURED_SLOW)


def _measure(configs: dict) -> None:
    import json
    import os
    import subprocess
    import sys

    # glibc's dynamic mmap threshold lets a freed large block serve later tensors from the heap,
    # so that the peak measured varied by 30 % between runs (65-85 MB for the NTF case, which
    # failed the bound now and then); a fixed threshold maps every tensor of 64 KiB or more on
    # its own (measured: 83 MB in every run)
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MALLOC_MMAP_THRESHOLD_": "65536",
        "MALLOC_TRIM_THRESHOLD_": "0",
    }
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-c", _MEASURE, json.dumps(cfg)], env=env, stdout=subprocess.PIPE, text=True
        )
        for name, cfg in configs.items()
    }
    for name, proc in procs.items():
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, name
        r = json.loads(out.strip().splitlines()[-1])
        assert r["peak"] <= r["estimate"] <= 2.2 * r["peak"] + 8 * 2**20, (name, r)


# ----------------------------------------------------------------------------------------------
# the entry points refuse before the work


class TestRefusedBeforeTheWork:
    def test_depth_in_the_wrong_unit(self):
        """The issue's 48 x 48 depth map read as millimetres (0.5-2 dpt -> 500-2000 dpt): 24 GB."""
        from gazelayer import render, scene

        sc = scene.builtin("candle", 48)
        wrong = scene.Scene(sc.color, 1 / (sc.depth_dpt.clamp_min(0.5) * 1e-3), sc.fov_rad)
        with pytest.raises(
            CostError, match=r"focal stack: needs about .* GiB \(depth layers .* are they in diopters"
        ):
            render.focal_stack(wrong, [1.0])

    def test_ntf_with_a_slice_far_from_both_layers(self):
        import torch

        from gazelayer import decompose, layers, optics

        d = optics.prototype().window(32)
        args = (
            torch.rand(3, 3, 32, 32),
            torch.tensor([1e3, 1.0, 2.0]),
            torch.full((3,), 1 / 3),
            layers.LayerGeometry(2.0, 1.0, d.fov_rad),
            16,
        )
        with pytest.raises(CostError, match="NTF: needs about"):
            decompose.ntf(*args, decompose.NTFSettings.paper(tol=1e-4))

    def test_the_callers_limit(self, monkeypatch):
        import torch

        from gazelayer import layers, render, scene

        monkeypatch.delenv(cost.MAX_MEMORY_ENV, raising=False)
        sc = scene.builtin("candle", 32)
        with pytest.raises(CostError, match="limit of 1000 B"):
            render.dof_image(sc, 1.0, max_bytes=1000)
        assert render.dof_image(sc, 1.0, max_bytes=2**30).shape == (3, 32, 32)
        with pytest.raises(CostError, match="forward model: needs about"):
            layers.perceive(
                torch.rand(3, 16, 16),
                torch.rand(3, 32, 32),
                layers.LayerGeometry(2.0, 1.0, sc.fov_rad),
                1.5,
                max_bytes=1000,
            )
        monkeypatch.setenv(cost.MAX_MEMORY_ENV, "1K")  # the default follows --max-memory
        with pytest.raises(CostError, match="limit of 1 KiB"):
            render.dof_image(sc, 1.0)

    def test_planner_refuses_when_asked_not_when_advanced(self):
        from gazelayer import displays, planner, scene
        from gazelayer.focus import ViewVolume

        sc = scene.builtin("shelf", 32)
        display = displays.display_for(sc)
        config = planner.PlannerConfig(max_bytes=10_000)
        plan = planner.Planner(display, config).plan(displays.Target(1.0, ViewVolume(1.3, 0.8)))
        with pytest.raises(CostError, match=r"the focal stack \+ NTF|focal stack"):
            planner.steps(plan, sc)  # at the call, before any pixel

    def test_simulate_checks_every_part_first(self, monkeypatch, capsys):
        import gazelayer.render as render

        def no_work(*a, **k):
            raise AssertionError("a part was computed before the cost was checked")

        monkeypatch.setattr(render, "focal_stack", no_work)
        assert main(["--max-memory", "1M", "simulate", "--size", "32", "--compare", "ours", "static_lf"]) == 2
        err = capsys.readouterr().err
        assert "needs about" in err and "more than the limit of 1 MiB" in err and "Traceback" not in err

    def test_web_request_over_its_limit_is_a_422(self):
        """The viewer's per-request limit (at 32 px the static light field needs about 220 MiB,
        the varifocal display about 1 MiB)."""
        from fastapi.testclient import TestClient

        from gazelayer.web import ViewerConfig, create_app

        with TestClient(
            create_app(ViewerConfig(full_px=32, preview_px=16, max_request_bytes=16 * 2**20))
        ) as client:
            r = client.post("/api/compute", json={"scene": "shelf", "architecture": "static_lf"})
            assert r.status_code == 422, r.text
            assert "needs about" in r.json()["detail"] and "limit of 16 MiB" in r.json()["detail"]
            ok = client.post("/api/compute", json={"scene": "shelf", "architecture": "varifocal"})
            assert ok.status_code == 200 and ok.json()["stale"] is False


_SCENE = """
import json, re, sys, torch
from gazelayer import cost, scene
def kb(field):
    return int(re.search(field + r":\\s+(\\d+)", open("/proc/self/status").read()).group(1)) * 1024
out = {}
for name in scene.names():
    before = kb("VmRSS")
    open("/proc/self/clear_refs", "w").write("5")
    scene.named(name, 256)
    out[name] = {"peak": kb("VmHWM") - before, "estimate": cost.scene_cost(256).bytes}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_scene_cost_bounds_building_the_scene():
    """Building every scene by name takes at most :func:`gazelayer.cost.scene_cost` (measured in a
    fresh process, the peak reset before each)."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _SCENE], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for name, r in json.loads(out.stdout.strip().splitlines()[-1]).items():
        assert r["peak"] <= r["estimate"], (name, r)
