"""Fit the two layers with ``torch.optim.Adam`` through the differentiable display model, beside
the project's NTF (paper Sec. 3.4, Eq. 3): same scene, stack, weights, eye and start.

    PYTHONPATH=src python examples/fit_with_adam.py             # the example: Adam, then NTF
    PYTHONPATH=src python examples/fit_with_adam.py --measure   # interleaved timings (one thread)

The scene is ``bench.bench_planes_scene`` (two textured planes at 1.3 and 1.0 dpt, the layers'
planes), its focal stack every 0.1 dpt between them, equal weights, the fitting eye (accurate,
cells of ``decompose.FIT_CELL_PX``), and the depth split as the start of both.
"""

from __future__ import annotations

import argparse
import time

import torch

from gazelayer import bench, decompose, displays, layers, render


def problem(size: int):
    """The stack, its focus distances (dpt), weights, geometry, front grid and the start."""
    scene = bench.bench_planes_scene(size)
    display = displays.display_for(scene)
    focus = torch.tensor([1.0, 1.1, 1.2, 1.3], dtype=torch.float64)
    stack = render.focal_stack(scene, focus, display.eye)
    weights = torch.full((4,), 0.25, dtype=torch.float64)
    geometry = layers.LayerGeometry(1.3, 1.0, scene.fov_rad, display.eye)
    front_hw = display.front_hw((size, size))
    start = decompose.depth_split(scene.color, scene.depth_dpt, 1.3, 1.0, front_hw, floor=0.05)
    return stack, focus, weights, geometry, front_hw, start


def adam(stack, focus, weights, geometry, front_hw, start, *, steps=150, lr=0.02, seconds=None):
    """``(front, back, [(wall s, CPU s, objective), ...])``: projected Adam on the patterns (each step
    clamped back into Eq. 3's box ``0 <= p <= 1``)."""
    model = layers.StackModel.create(
        geometry, front_hw, stack.shape[-2:], focus, cell_px=decompose.FIT_CELL_PX
    )
    patterns = [p.clone().requires_grad_() for p in start]
    opt = torch.optim.Adam(patterns, lr=lr)
    trace, t0, c0 = [], time.perf_counter(), time.process_time()
    for _ in range(steps):
        opt.zero_grad()
        loss = decompose.weighted_objective(stack, model.perceive(*patterns), weights)
        loss.backward()
        opt.step()
        with torch.no_grad():
            for p in patterns:
                p.clamp_(0.0, 1.0)
        trace.append(
            (time.perf_counter() - t0, time.process_time() - c0, float(loss.detach()))
        )  # before the step
        if seconds is not None and trace[-1][0] > seconds:
            break
    return patterns[0].detach(), patterns[1].detach(), trace


def ntf(stack, focus, weights, geometry, front_hw, start, settings=None):
    """``(front, back, [(wall s, CPU s, objective), ...])``: the planner's NTF from the same start."""
    trace, t0, c0 = [], time.perf_counter(), time.process_time()
    settings = decompose.NTFSettings() if settings is None else settings
    for s in decompose.ntf_steps(stack, focus, weights, geometry, front_hw, settings, init=start):
        trace.append((time.perf_counter() - t0, time.process_time() - c0, s.objective))
    return s.front, s.back, trace


def at(trace, cpu_s):
    """The best objective reached by ``cpu_s`` seconds of CPU time."""
    return min([o for _, c, o in trace if c <= cpu_s] or [trace[0][2]])


def measure(size: int, repeats: int, lr: float) -> None:
    """NTF and Adam interleaved (NTF, Adam, NTF, ...), ``repeats`` each; the fastest run of each
    (by CPU time per iteration) is reported. Adam runs for three times NTF's wall time."""
    args = problem(size)
    settings = decompose.NTFSettings(max_iterations=30, tol=0.0)
    runs = {"ntf": [], "adam": []}
    for _ in range(repeats):
        runs["ntf"].append(ntf(*args, settings)[2])
        runs["adam"].append(adam(*args, steps=10_000, lr=lr, seconds=3 * runs["ntf"][-1][-1][0])[2])
    tn = min(runs["ntf"], key=lambda tr: tr[-1][1])
    ta = min(runs["adam"], key=lambda tr: tr[-1][1] / len(tr))
    (wall_n, cpu_n, o_n), (wall_a, cpu_a, _) = tn[-1], ta[-1]
    reach = next(((w, c) for w, c, o in ta if o <= o_n), None)
    print(
        f"{size} px, {repeats} interleaved repeats (fastest by CPU), one thread, load {open('/proc/loadavg').read().split()[0]}"
    )
    print(f"start objective: NTF {tn[0][2]:.4g}, Adam {ta[0][2]:.4g}")
    print(
        f"NTF (planner defaults, {len(tn) - 1} iterations): {cpu_n * 1e3:.0f} ms CPU ({wall_n * 1e3:.0f} wall), objective {o_n:.4g}"
    )
    print(
        f"Adam (lr {lr}) at NTF's CPU time: objective {at(ta, cpu_n):.4g}; {len(ta)} steps: {cpu_a * 1e3:.0f} ms CPU ({wall_a * 1e3:.0f} wall), best {min(o for *_, o in ta):.4g}"
    )
    print(
        "Adam reaches NTF's objective "
        + ("never" if reach is None else f"at {reach[1] * 1e3:.0f} ms CPU ({reach[0] * 1e3:.0f} wall)")
    )
    print(
        f"per iteration (CPU): NTF {cpu_n / (len(tn) - 1) * 1e3:.1f} ms, Adam {cpu_a / len(ta) * 1e3:.1f} ms"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--measure", action="store_true", help="interleaved timings of NTF and Adam")
    p.add_argument("--size", type=int, default=96, help="back pixels across (default 96)")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats (default 5)")
    p.add_argument("--lr", type=float, default=0.02, help="Adam's learning rate (default 0.02)")
    a = p.parse_args()
    torch.set_num_threads(1)
    if a.measure:
        measure(a.size, a.repeats, a.lr)
        return
    args = problem(a.size)
    _, _, ta = adam(*args, lr=a.lr)
    _, _, tn = ntf(*args)
    print(f"Adam: {len(ta)} steps, objective {ta[0][2]:.4g} -> {ta[-1][2]:.4g} in {ta[-1][1]:.2f} s CPU")
    print(
        f"NTF:  {len(tn) - 1} iterations, objective {tn[0][2]:.4g} -> {tn[-1][2]:.4g} in {tn[-1][1]:.2f} s CPU"
    )


if __name__ == "__main__":
    main()
