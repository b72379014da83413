"""The fixation study: how often the view volume misses the true focus, and what it costs, per
fusion strategy (beyond the paper: Sec. 5.3's "ours worst" case, measured).

Method. For every scene (the built-ins over the display's whole field, and the Middlebury
miniature, :func:`gazelayer.evaluate.windows.full_field_scene`), ``fixations`` points where a real
user looks (:func:`fixation_points`): in equal thirds anywhere on a surface, on the near side of
a depth edge, and on thin objects (nearer structures narrower than 1 deg, found by a grey-level
opening of the depth map). The same points serve every accuracy and strategy. For each point and
tracker accuracy (:class:`gazelayer.tracking.model.TrackerModel`: angular error on each eye, the
vergence following from the two rays; held over a fixation with per-sample jitter by default),
the eye first fixates another point for 0.3 s, then this one for a duration drawn in 200-400 ms;
the tracker samples at 200 Hz. At a frame drawn uniformly from 0.1 s into the fixation to its end,
each strategy reads the samples as the runtime does (:class:`gazelayer.fusion.Fuser`: the
runtime's gaze window, the median of the last 0.1 s, or the fixation filter), and :func:`gazelayer.fusion.fuse` gives the view
volume, which the display (:class:`gazelayer.displays.Ours` with the study's decomposition
budget, :func:`gazelayer.evaluate.setup.make_architecture`) clamps and turns into a mode and
patterns.

Per fixation and strategy: the volume, the mode, **miss** (the true focus -- the depth of the
fixated pixel -- lies outside ``[far, near]`` by more than ``miss_tol_dpt``, by default half the
depth quantum: rounding) and the **perceived quality at the true focus**: PSNR and SSIM of what the
eye focused at the true depth sees against the depth-of-field ground truth, over the fovea (the
central ``eval_px`` = 32 px, 1 deg, around the fixated pixel).

The fast proxy (validated by :func:`validate_proxy`): the patterns are computed for a small
window of ``window_px`` pixels around the fixation (not the whole field), with the study's capped
pupil sampling and iteration budget; strategies that arrive at the same volume and U share one
decomposition. The full computation decomposes a window ``validate_px`` wide with the fit's
uncapped pupil cells (``max_views_side=None``) and more iterations, and is compared with the
proxy fixation by fixation. Both are judged by the same eye, the accurate one of issue 13
(:meth:`gazelayer.displays.Shown.perceive`).

Output: ``{"default": NAME, "results": [{"strategy", "scene", "accuracy_deg", "fixations",
"miss_rate", "psnr_median_db", "psnr_p5_db"}]}``, a Markdown table and a plot; the per-fixation
records are kept under ``"records"`` by :func:`fixation_study` for the analyses (PSNR is capped at
:data:`PSNR_CAP_DB` so that a perfect varifocal frame stays a number).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from gazelayer import atomic, metrics, render
from gazelayer.certify import Solver
from gazelayer.displays import Target
from gazelayer.evaluate import convergence
from gazelayer.evaluate.setup import DisplayKind, StudySize, make_architecture
from gazelayer.evaluate.sweep import run_cases
from gazelayer.evaluate.windows import MIDDLEBURY_SCALE, crop, full_field_scene
from gazelayer.focus import Mode, ModeThresholds
from gazelayer.fusion import DEFAULT_FUSION, Fusion, FusionSettings, PosteriorSettings
from gazelayer.optics import DisplaySpec, prototype
from gazelayer.planner import Planner
from gazelayer.planner import Reading as PlannerReading
from gazelayer.scene import names as scene_names
from gazelayer.tracking import GazeSample
from gazelayer.tracking.decode import GazeKind
from gazelayer.tracking.intake import Received
from gazelayer.tracking.model import NoiseModel, TrackerModel

__all__ = [
    "PSNR_CAP_DB",
    "CATEGORIES",
    "FixationPoint",
    "FixationConfig",
    "fixation_points",
    "fixation_case",
    "fixation_study",
    "summarise",
    "targets",
    "markdown_table",
    "plot_fixations",
    "validate_proxy",
]

CASE_VERSION = "2"
PSNR_CAP_DB = 99.0
"""PSNR above this (dB) is reported as this: a frame identical to the ground truth."""

CATEGORIES = ("surface", "edge", "thin")
"""Where the fixations look, in equal thirds."""

_PREVIOUS_S = 0.3  # the previous fixation's duration, s
_SETTLE_S = 0.1  # the earliest evaluated frame after the fixation starts, s
_EDGE_DPT = 0.2  # a depth step at least this large makes an edge or a thin object, dpt
_THIN_RAD = math.radians(1.0)  # objects narrower than this are thin


@dataclass(frozen=True)
class FixationPoint:
    """Where a fixation looks: the pixel ``(row_px, col_px)`` of the full-field scene, its
    category (:data:`CATEGORIES`) and its depth ``focus_dpt`` (the true focus)."""

    row_px: int
    col_px: int
    category: str
    focus_dpt: float


@dataclass(frozen=True)
class FixationConfig:
    """One fixation study.

    Attributes:
        scenes: scene names (built-ins and ``"middlebury"``).
        accuracies_deg: tracker accuracies in degrees (each eye's error per component).
        strategies: the fusion strategies compared.
        fixations: fixation points per scene.
        noise: how the tracker error evolves (:class:`NoiseModel`).
        precision_deg: per-sample jitter in degrees (with :attr:`NoiseModel.PER_FIXATION`).
        vergence_bias_deg: constant extra convergence in degrees.
        eye_correlation: correlation between the two eyes' errors, in [0, 1).
        blink_rate: probability that a sample is lost.
        monocular_rate: probability that a sample has no vergence.
        window_px: side of the window decomposed per fixation (the proxy), back pixels.
        eval_px: side of the foveal window the quality is measured on, back pixels.
        size: decomposition budget (NTF iterations, pupil-view cap, stack spacing); its ``n_px``
            is not used (``window_px`` is).
        thresholds: mode thresholds (Sec. 5.2).
        posterior: the error models and interval of :attr:`Fusion.POSTERIOR`.
        middlebury_scale: geometric scale of the Middlebury miniature.
        margin_px: border of the field kept free of fixation points, in pixels (``None``: half the
            window, so that it fits).
        quality: compute the perceived quality (else only volumes, modes and misses).
        miss_tol_dpt: how far outside the volume (dpt) the true focus may lie before it counts as
            a miss.
        chunk: fixations per case of the sweep.
        seed: seed of the points and the tracker noise.
    """

    scenes: tuple[str, ...] = ("hall", "shelf", "candle", "middlebury")
    accuracies_deg: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
    strategies: tuple[Fusion, ...] = tuple(Fusion)
    fixations: int = 200
    noise: NoiseModel = NoiseModel.PER_FIXATION
    precision_deg: float = 0.1
    vergence_bias_deg: float = 0.0
    eye_correlation: float = 0.0
    blink_rate: float = 0.0
    monocular_rate: float = 0.0
    window_px: int = 64
    eval_px: int = 32
    size: StudySize = field(default_factory=lambda: StudySize(ntf_iterations=10, max_views_side=5))
    thresholds: ModeThresholds = field(default_factory=ModeThresholds)
    posterior: PosteriorSettings = field(default_factory=PosteriorSettings)
    middlebury_scale: float = MIDDLEBURY_SCALE
    margin_px: int | None = None
    quality: bool = True
    miss_tol_dpt: float = 0.005
    chunk: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.scenes or not all(s in scene_names() for s in self.scenes):
            raise ValueError(f"scenes must be a non-empty tuple of {scene_names()}, got {self.scenes!r}")
        if not self.accuracies_deg or not all(0 < a <= 10 for a in self.accuracies_deg):
            raise ValueError(f"accuracies_deg must be in (0, 10] deg, got {self.accuracies_deg!r}")
        if not self.strategies or not all(isinstance(s, Fusion) for s in self.strategies):
            raise ValueError(f"strategies must be Fusion values, got {self.strategies!r}")
        if self.margin_px is not None and not (isinstance(self.margin_px, int) and self.margin_px >= 0):
            raise ValueError(f"margin_px must be None or an int >= 0, got {self.margin_px!r}")
        for name in ("fixations", "window_px", "eval_px", "chunk"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if not 11 <= self.eval_px <= self.window_px:
            raise ValueError(f"need 11 <= eval_px <= window_px, got {self.eval_px}, {self.window_px}")
        if not self.miss_tol_dpt >= 0:
            raise ValueError(f"miss_tol_dpt must be >= 0, got {self.miss_tol_dpt!r}")
        self.tracker(1.0)  # validates the tracker settings

    def tracker(self, accuracy_deg: float) -> TrackerModel:
        """The tracker model at ``accuracy_deg``."""
        return TrackerModel(
            accuracy_deg,
            noise=self.noise,
            precision_deg=self.precision_deg,
            vergence_bias_deg=self.vergence_bias_deg,
            eye_correlation=self.eye_correlation,
            blink_rate=self.blink_rate,
            monocular_rate=self.monocular_rate,
        )

    @staticmethod
    def quick() -> FixationConfig:
        """Every scene, 1 and 2 deg (the targets' accuracies), 48 fixations per scene."""
        return FixationConfig(accuracies_deg=(1.0, 2.0), fixations=48)

    @staticmethod
    def full() -> FixationConfig:
        """Every scene and accuracy, 200 fixations per scene."""
        return FixationConfig()

    @staticmethod
    def tiny() -> FixationConfig:
        """A smoke size for tests: one scene, one accuracy, a few fixations, small windows."""
        return FixationConfig(
            scenes=("candle",),
            accuracies_deg=(2.0,),
            fixations=6,
            window_px=24,
            eval_px=16,
            size=StudySize(n_px=24, ntf_iterations=3, max_views_side=3, spacing_dpt=0.25),
            chunk=3,
        )

    def to_dict(self) -> dict:
        """JSON-able form (round trip: :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["strategies"] = [s.value for s in self.strategies]
        d["noise"] = self.noise.value
        d["scenes"], d["accuracies_deg"] = list(self.scenes), list(self.accuracies_deg)
        return d

    @staticmethod
    def from_dict(d: dict) -> FixationConfig:
        d = dict(d)
        d["strategies"] = tuple(Fusion(s) for s in d["strategies"])
        d["noise"] = NoiseModel(d["noise"])
        d["scenes"], d["accuracies_deg"] = tuple(d["scenes"]), tuple(d["accuracies_deg"])
        d["size"] = StudySize.from_dict(d["size"])
        d["thresholds"] = ModeThresholds(**d["thresholds"])
        d["posterior"] = PosteriorSettings(**d["posterior"])
        return FixationConfig(**d)


# --------------------------------------------------------------------------------------------
# where the user looks


def _pitch(display: DisplaySpec) -> float:
    return display.back.pitch_rad


def fixation_points(
    depth_dpt: torch.Tensor, n: int, seed: int, margin_px: int, display: DisplaySpec, pitch_rad: float
) -> list[FixationPoint]:
    """``n`` fixation points on a depth map, cycling through :data:`CATEGORIES`.

    * ``surface``: any pixel;
    * ``edge``: the near side of a depth step -- a pixel with a surface at least 0.2 dpt farther
      within 3 px, and no nearer one within 1 px;
    * ``thin``: a pixel of a structure narrower than 1 deg and at least 0.2 dpt nearer than what
      surrounds it (the depth map minus its grey-level opening by a 1 deg square).

    Only pixels at least ``margin_px`` from the border whose depth the display can reach count; a
    category without any such pixel falls back to ``surface`` (and is recorded as such).

    Args:
        depth_dpt: ``(H, W)`` depth map in dpt.
        n: number of points.
        seed: seed of the draw.
        margin_px: border kept free, in pixels.
        display: the headset (its reachable range).
        pitch_rad: the map's angular pitch in rad per pixel.
    """
    from scipy import ndimage

    d = depth_dpt.detach().cpu().double().numpy()
    h, w = d.shape
    if not 0 <= margin_px < min(h, w) // 2:
        raise ValueError(f"margin_px must lie in [0, {min(h, w) // 2}), got {margin_px!r}")
    ok = np.zeros_like(d, dtype=bool)
    ok[margin_px : h - margin_px, margin_px : w - margin_px] = True
    ok &= (d >= display.far_limit_dpt) & (d <= display.near_limit_dpt)
    edge = ok & (d - ndimage.grey_erosion(d, size=(7, 7)) > _EDGE_DPT)
    edge &= ndimage.grey_dilation(d, size=(3, 3)) - d < 0.05
    k = max(3, round(_THIN_RAD / pitch_rad))
    thin = ok & (d - ndimage.grey_opening(d, size=(k, k)) > _EDGE_DPT)
    masks = {"surface": ok, "edge": edge, "thin": thin}
    if not ok.any():
        raise ValueError("no pixel of the depth map lies inside the margin and the display's reach")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        cat = CATEGORIES[i % len(CATEGORIES)]
        if not masks[cat].any():
            cat = "surface"
        idx = np.flatnonzero(masks[cat])
        p = int(idx[rng.integers(idx.size)])
        r, c = divmod(p, w)
        out.append(FixationPoint(r, c, cat, float(d[r, c])))
    return out


def _released(sample: GazeSample) -> Received:
    """A simulated sample as the runtime receives it: at its timestamp, binocular when it has a
    vergence, one eye's ray otherwise."""
    kind = GazeKind.BINOCULAR_3D if sample.vergence_dpt is not None else GazeKind.EYE_RAY
    return Received(sample, sample.timestamp_s, kind)


def _gaze_of(r: int, c: int, shape: tuple[int, int], pitch: float) -> tuple[float, float]:
    h, w = shape
    return ((c + 0.5 - w / 2) * pitch, (r + 0.5 - h / 2) * pitch)


# --------------------------------------------------------------------------------------------
# one case: a chunk of fixations of one scene at one accuracy


def _points(config: FixationConfig, scene_name: str) -> list[FixationPoint]:
    display = prototype()
    scene = full_field_scene(scene_name, display.back.n_px, _pitch(display), config.middlebury_scale)
    margin = config.window_px // 2 + 1 if config.margin_px is None else config.margin_px
    seed = int(np.random.SeedSequence([config.seed, *scene_name.encode()]).generate_state(1)[0])
    return fixation_points(scene.depth_dpt, config.fixations, seed, margin, display, scene.pitch_rad)


def _quality(
    scene,
    point: FixationPoint,
    target: Target,
    config: FixationConfig,
    cache: dict,
    gt_cache: dict,
    certificates: list,
    check: bool,
) -> dict:
    """PSNR/SSIM at the true focus over the fovea, for one strategy's target (shared by identical
    targets). A new fit's certificate is appended to ``certificates`` (with the gap to the
    reference when ``check`` and it is the chunk's first fit)."""
    key = (
        target.volume.near_dpt,
        target.volume.far_dpt,
        target.focus_dpt,
        tuple(target.depths_dpt.tolist()),
        tuple(target.weights.tolist()),
    )
    if key in cache:
        return cache[key]
    n = config.window_px
    h, w = scene.depth_dpt.shape
    r0 = min(max(point.row_px - n // 2, 0), h - n)
    c0 = min(max(point.col_px - n // 2, 0), w - n)
    window = crop(scene, r0, c0, n)
    display = prototype().window(n)
    arch = make_architecture(DisplayKind.OURS, display, config.size, config.thresholds)
    shown = arch.show(window, target)
    plan = arch.plan(target)
    if plan.mode is not Mode.VARIFOCAL:
        first = check and not any(c.get("gap") is not None for c in certificates)
        certificates.append(convergence.fit_certificate(plan, window, shown.front, shown.back, check=first))
    if "gt" not in gt_cache:
        gt_cache["gt"] = render.dof_image(window, point.focus_dpt, display.eye)
    gt = gt_cache["gt"]
    perceived = shown.perceive(point.focus_dpt).clamp(0, 1)
    e = config.eval_px
    er = min(max(point.row_px - r0 - e // 2, 0), n - e)
    ec = min(max(point.col_px - c0 - e // 2, 0), n - e)
    a, b = perceived[:, er : er + e, ec : ec + e], gt[:, er : er + e, ec : ec + e]
    out = {"psnr_db": min(PSNR_CAP_DB, metrics.psnr(a, b)), "ssim": metrics.ssim(a, b)}
    cache[key] = out
    return out


def fixation_case(case: dict) -> dict:
    """One chunk of fixations (a sweep case): ``{"config", "scene", "accuracy_deg", "first",
    "count"}`` (and ``"check"``: the chunk's first fit gets its gap to the reference optimum,
    :mod:`gazelayer.evaluate.convergence`) -> ``{"records": [...], "certificates": [...]}``, one
    record per fixation with, per strategy, the volume, the mode, the estimate's source, the miss
    and the quality, and the certificate of every fit the chunk ran (with ``config.quality``)."""
    config = FixationConfig.from_dict(case["config"])
    scene_name, acc = case["scene"], float(case["accuracy_deg"])
    scene = full_field_scene(scene_name, prototype().back.n_px, _pitch(prototype()), config.middlebury_scale)
    display = prototype().window(scene.width)  # the field the scene's depth map spans
    depth = scene.depth_dpt
    shape = tuple(depth.shape)
    points = _points(config, scene_name)
    tracker = config.tracker(acc)
    records, certificates = [], []
    for i in range(case["first"], min(case["first"] + case["count"], len(points))):
        p = points[i]
        rng = np.random.default_rng([config.seed, *scene_name.encode(), i, round(acc * 1000)])
        prev = points[int(rng.integers(len(points)))]
        duration = float(rng.uniform(0.2, 0.4))
        samples = tracker.fixation(
            _gaze_of(prev.row_px, prev.col_px, shape, scene.pitch_rad), prev.focus_dpt, _PREVIOUS_S, rng
        )
        samples += tracker.fixation(
            _gaze_of(p.row_px, p.col_px, shape, scene.pitch_rad),
            p.focus_dpt,
            duration,
            rng,
            start_s=_PREVIOUS_S,
        )
        t_eval = _PREVIOUS_S + float(rng.uniform(_SETTLE_S, duration))
        seen = [_released(s) for s in samples if s.timestamp_s <= t_eval]
        cache: dict = {}
        gt_cache: dict = {}
        per = {}
        for strategy in config.strategies:
            settings = FusionSettings(strategy, posterior=config.posterior)
            planner = Planner(
                display, dataclasses.replace(config.size.planner_config(config.thresholds), fusion=settings)
            )
            fuser = settings.fuser()
            fuser.extend(seen)
            r = fuser.reading(t_eval)
            reading = None if r is None else PlannerReading(r.gaze_rad, r.vergence_dpt, acc, tracker.ipd_m)
            fused = planner.estimate(depth, reading)
            target = planner.target(fused)
            plan = planner.plan(target)
            v = plan.volume
            outside = max(v.far_dpt - p.focus_dpt, p.focus_dpt - v.near_dpt, 0.0)
            rec = {
                "near_dpt": v.near_dpt,
                "far_dpt": v.far_dpt,
                "mode": plan.mode.value,
                "source": fused.estimate.source.value,
                "outside_dpt": outside,
                "miss": outside > config.miss_tol_dpt,
            }
            if config.quality:
                rec.update(
                    _quality(scene, p, target, config, cache, gt_cache, certificates, bool(case.get("check")))
                )
            per[strategy.value] = rec
        records.append({"index": i, "category": p.category, "focus_dpt": p.focus_dpt, "strategies": per})
    return {"records": records, "certificates": certificates}


# --------------------------------------------------------------------------------------------
# the study


def _cases(config: FixationConfig) -> list[dict]:
    cfg = config.to_dict()
    return [
        {"config": cfg, "scene": s, "accuracy_deg": a, "first": f, "count": config.chunk}
        for s in config.scenes
        for a in config.accuracies_deg
        for f in range(0, config.fixations, config.chunk)
    ]


def summarise(records: list[dict], strategies, scene: str, accuracy_deg: float) -> list[dict]:
    """The result rows of one scene and accuracy from its fixation records."""
    rows = []
    for s in strategies:
        name = s.value if isinstance(s, Fusion) else s
        recs = [r["strategies"][name] for r in records]
        psnr = np.array([r["psnr_db"] for r in recs if "psnr_db" in r], dtype=np.float64)
        rows.append(
            {
                "strategy": name,
                "scene": scene,
                "accuracy_deg": accuracy_deg,
                "fixations": len(recs),
                "miss_rate": float(np.mean([r["miss"] for r in recs])) if recs else math.nan,
                "psnr_median_db": float(np.median(psnr)) if psnr.size else None,
                "psnr_p5_db": float(np.percentile(psnr, 5)) if psnr.size else None,
            }
        )
    return rows


def fixation_study(
    config: FixationConfig | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    cache_dir: str | None = None,
    progress: bool = True,
) -> dict:
    """Run the study: ``{"default", "results", "records", "config", "solver", "convergence",
    "verdict", "seconds"}`` (``records``: per scene name and accuracy, the per-fixation records of
    :func:`fixation_case`; ``convergence``: every fit's certificate, the first fit of
    :func:`gazelayer.evaluate.convergence.checked` chunks against the reference); ``config``
    defaults to :meth:`FixationConfig.quick`."""
    config = FixationConfig.quick() if config is None else config
    start = time.perf_counter()
    cases = _cases(config)
    sweep = dict(
        cache_dir=cache_dir, scheduler=scheduler, workers=workers, version=CASE_VERSION, progress=progress
    )
    out = run_cases(fixation_case, cases, desc="fixations", **sweep)
    certified = convergence.certify_sweep(
        fixation_case, cases, out, Solver(config.size.solver), desc="fixations: certificates", **sweep
    )
    grouped: dict[tuple[str, float], list[dict]] = {}
    for case, res in zip(cases, out):
        grouped.setdefault((case["scene"], case["accuracy_deg"]), []).extend(res["records"])
    results, records = [], {}
    for (scene, acc), recs in grouped.items():
        results.extend(summarise(recs, config.strategies, scene, acc))
        records[f"{scene}@{acc:g}"] = recs
    return {
        "default": DEFAULT_FUSION.value,
        "results": results,
        "records": records,
        "config": config.to_dict(),
        "solver": config.size.solver,
        **certified,
        "seconds": time.perf_counter() - start,
    }


def targets(result: dict, builtin=("hall", "shelf", "candle"), accuracies=(1.0, 2.0)) -> list[dict]:
    """Issue 20's targets per strategy and accuracy, pooled over the built-in scenes: the miss
    rate against the paper's (target: at most half), the median PSNR's change (at most -0.5 dB) and
    the 5th percentile's (must improve)."""
    out = []
    for acc in accuracies:
        pooled: dict[str, list[dict]] = {}
        for key, recs in result["records"].items():
            scene, a = key.rsplit("@", 1)
            if scene in builtin and float(a) == acc:
                for r in recs:
                    for s, rec in r["strategies"].items():
                        pooled.setdefault(s, []).append(rec)
        if "paper" not in pooled:
            continue

        def stats(recs):
            p = np.array([r["psnr_db"] for r in recs if "psnr_db" in r])
            miss = float(np.mean([r["miss"] for r in recs]))
            return (
                miss,
                (float(np.median(p)) if p.size else math.nan),
                (float(np.percentile(p, 5)) if p.size else math.nan),
            )

        m0, med0, p50 = stats(pooled["paper"])
        for s, recs in pooled.items():
            m, med, p5 = stats(recs)
            quality = not (math.isnan(med) or math.isnan(med0))  # False under --no-quality
            out.append(
                {
                    "strategy": s,
                    "accuracy_deg": acc,
                    "fixations": len(recs),
                    "miss_rate": m,
                    "paper_miss_rate": m0,
                    "miss_halved": m <= m0 / 2,
                    "psnr_median_change_db": med - med0 if quality else None,
                    "median_within_0_5_db": med - med0 >= -0.5 if quality else None,
                    "psnr_p5_change_db": p5 - p50 if quality else None,
                    "p5_improves": p5 > p50 if quality else None,
                }
            )
    return out


def markdown_table(result: dict) -> str:
    """The results as a Markdown table: miss rate and PSNR median / 5th percentile per strategy
    (columns) for each scene and accuracy (rows), followed by its legend (:data:`LEGEND`)."""
    strategies = list(dict.fromkeys(r["strategy"] for r in result["results"]))
    head = "| scene | accuracy | fixations | " + " | ".join(strategies) + " |"
    lines = [head, "|" + "---|" * (3 + len(strategies))]
    cells: dict[tuple[str, float], dict[str, dict]] = {}
    for r in result["results"]:
        cells.setdefault((r["scene"], r["accuracy_deg"]), {})[r["strategy"]] = r
    for (scene, acc), row in cells.items():
        n = next(iter(row.values()))["fixations"]

        def cell(r):
            if r["psnr_median_db"] is None:
                return f"{r['miss_rate']:.0%}"
            return f"{r['miss_rate']:.0%} · {r['psnr_median_db']:.1f} / {r['psnr_p5_db']:.1f}"

        lines.append(f"| {scene} | {acc:g}° | {n} | " + " | ".join(cell(row[s]) for s in strategies) + " |")
    lines += ["", LEGEND]
    return "\n".join(lines)


#: What a cell of :func:`markdown_table` holds.
LEGEND = (
    "Each cell: miss rate (the share of fixations whose true focus lies outside the view volume by more "
    "than the tolerance) · PSNR in dB of the fovea at the true focus, median / 5th percentile over the "
    "fixations; a miss rate alone: the strategy was not rendered."
)


def plot_fixations(result: dict, path) -> None:
    """Miss rate and PSNR (median, 5th percentile) against accuracy per strategy, one column per
    scene, as a PNG."""
    from matplotlib.figure import Figure

    scenes = list(dict.fromkeys(r["scene"] for r in result["results"]))
    strategies = list(dict.fromkeys(r["strategy"] for r in result["results"]))
    fig = Figure(figsize=(3.2 * len(scenes), 5.6), layout="constrained")
    axes = fig.subplots(2, len(scenes), squeeze=False)
    for j, scene in enumerate(scenes):
        for k, s in enumerate(strategies):
            rows = sorted(
                (r for r in result["results"] if r["scene"] == scene and r["strategy"] == s),
                key=lambda r: r["accuracy_deg"],
            )
            acc = [r["accuracy_deg"] for r in rows]
            colour = f"C{k}"
            axes[0, j].plot(acc, [100 * r["miss_rate"] for r in rows], "o-", color=colour, label=s)
            if rows and rows[0]["psnr_median_db"] is not None:
                axes[1, j].plot(
                    acc, [r["psnr_median_db"] for r in rows], "o-", color=colour, label=f"{s} median"
                )
                axes[1, j].plot(acc, [r["psnr_p5_db"] for r in rows], "v--", color=colour, alpha=0.7)
        axes[0, j].set_title(scene, fontsize=9)
        axes[0, j].set_ylabel("miss rate (%)")
        axes[1, j].set_ylabel("PSNR at the true focus (dB)\n— median, -- 5th percentile")
        axes[1, j].set_xlabel("tracker accuracy (deg)")
    axes[0, 0].legend(fontsize=7)
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)


# --------------------------------------------------------------------------------------------
# the proxy against the full computation


def validate_proxy(
    config: FixationConfig, fixations: int = 3, validate_px: int = 128, iterations: int = 30
) -> dict:
    """PSNR of the proxy (``config``'s window and budget) against the full computation (a window
    ``validate_px`` wide, the fit's uncapped pupil cells, ``iterations`` NTF iterations) for the first
    ``fixations`` fixations of every scene and accuracy of ``config`` and every distinct volume.

    Returns ``{"pairs": [[proxy_db, full_db], ...], "mean_abs_diff_db", "max_abs_diff_db",
    "spearman", "medians", "seconds"}``; ``pairs`` has one entry per distinct volume of a
    fixation, ``medians`` per strategy and accuracy the median PSNR over the fixations (every
    strategy's own frame) by the proxy and by the full computation,
    ``{strategy: {accuracy: [proxy_db, full_db]}}``: whether the proxy's bias changes a
    strategy's median against another's.
    """
    from scipy import stats

    start = time.perf_counter()
    # the same points for both: the proxy's margin
    small = dataclasses.replace(config, chunk=fixations, margin_px=config.window_px // 2 + 1)
    full = dataclasses.replace(
        small,
        window_px=validate_px,
        size=dataclasses.replace(config.size, ntf_iterations=iterations, max_views_side=None),
    )
    pairs = []
    per: dict[str, dict[float, list[list[float]]]] = {s.value: {} for s in config.strategies}
    for scene in config.scenes:
        for acc in config.accuracies_deg:
            case = {"scene": scene, "accuracy_deg": acc, "first": 0, "count": fixations}
            a = fixation_case({**case, "config": small.to_dict()})["records"]
            b = fixation_case({**case, "config": full.to_dict()})["records"]
            for ra, rb in zip(a, b):
                if (ra["index"], ra["focus_dpt"]) != (rb["index"], rb["focus_dpt"]):
                    raise RuntimeError(f"proxy and full computation look at different points: {ra} / {rb}")
                seen = set()
                for s in config.strategies:
                    pa, pb = ra["strategies"][s.value], rb["strategies"][s.value]
                    per[s.value].setdefault(acc, []).append([pa["psnr_db"], pb["psnr_db"]])
                    key = (pa["near_dpt"], pa["far_dpt"], pa["psnr_db"])
                    if key not in seen:
                        seen.add(key)
                        pairs.append([pa["psnr_db"], pb["psnr_db"]])
    p = np.array(pairs)
    diff = np.abs(p[:, 0] - p[:, 1])
    return {
        "pairs": pairs,
        "mean_abs_diff_db": float(diff.mean()),
        "max_abs_diff_db": float(diff.max()),
        "spearman": float(stats.spearmanr(p[:, 0], p[:, 1]).statistic) if len(p) > 2 else math.nan,
        "medians": {
            s: {a: np.median(np.array(v), axis=0).tolist() for a, v in by_acc.items()}
            for s, by_acc in per.items()
        },
        "seconds": time.perf_counter() - start,
    }
