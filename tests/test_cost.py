"""The cost model (issue 18, item 1): limits, sizes, messages."""

from __future__ import annotations

import pytest

from gazelayer import cost
from gazelayer.cli import main
from gazelayer.errors import CostError, InputError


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
