"""Every tensor of a few end-to-end runs, saved for a bit-for-bit comparison of two trees (a
refactoring must not change a value).

    PYTHONPATH=src python benchmarks/snapshot_outputs.py before.pt   # in one tree
    PYTHONPATH=src python benchmarks/snapshot_outputs.py after.pt    # in the other
    python benchmarks/snapshot_outputs.py --compare before.pt after.pt

The runs (one thread): the demo's case on ``hall`` at 64 px (``cli._case.run_case``: ours and the
conventional display, ground truths, patterns, perceived images), the planner's default plan and
the panel-aligned and layered modes forced on two textured planes at 48 px (every published
step's patterns), ten iterations of the paper's NTF on a three-slice stack, and ``perceive_stack``
of its patterns with both eyes.
"""

from __future__ import annotations

import argparse

import torch


def snapshot() -> dict[str, torch.Tensor]:
    from gazelayer import bench, decompose, displays, layers, planner
    from gazelayer import scene as scenes
    from gazelayer.cli import _case
    from gazelayer.tracking.synthetic import synthetic_sample

    out = {}
    sc = scenes.named("hall", 64)
    gaze = _case.default_gaze_rad(sc, 0.5)
    focus = sc.depth_at(gaze)
    s = synthetic_sample(gaze, focus, 0.5, seed=0)
    case = _case.run_case(
        sc,
        measured_gaze_rad=s.gaze_rad,
        measured_vergence_dpt=s.vergence_dpt,
        accuracy_deg=0.5,
        true_focus_dpt=focus,
        architectures=("conventional",),
        progress=False,
    )
    out.update({f"demo/{k}": v for k, v in case.images.items()})
    planes = bench.bench_planes_scene(48)
    display = displays.display_for(planes)
    for mode in (None, planner.Mode.PANEL_ALIGNED, planner.Mode.LAYERED):
        p = planner.Planner(display, planner.PlannerConfig(mode=mode))
        plan = p.plan(p.target(p.estimate(planes.depth_dpt, planner.Reading((0.0, 0.0), 1.15, 0.5))))
        for step in planner.steps(plan, planes):
            out[f"plan{mode}/{step.count}/front"], out[f"plan{mode}/{step.count}/back"] = (
                step.front,
                step.back,
            )
    g = layers.LayerGeometry(1.3, 1.0, planes.fov_rad)
    stack = torch.stack([planes.color * 0.9, planes.color * 0.8, planes.color])
    depths = torch.tensor([1.3, 1.15, 1.0], dtype=torch.float64)
    w = torch.tensor([0.3, 0.4, 0.3], dtype=torch.float64)
    r = decompose.ntf(stack, depths, w, g, 24, decompose.NTFSettings.paper(10, 1e-4))
    out["ntf/front"], out["ntf/back"], out["ntf/obj"] = r.front, r.back, r.objective
    for sampling in layers.PupilSampling:
        out[f"perceive/{sampling.value}"] = layers.perceive_stack(
            r.front, r.back, g, depths, sampling=sampling
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", help="where to save (one), or two snapshots with --compare")
    p.add_argument("--compare", action="store_true", help="compare two snapshots bit for bit")
    a = p.parse_args()
    torch.set_num_threads(1)
    if a.compare:
        before, after = (torch.load(f) for f in a.files)
        if before.keys() != after.keys():
            raise SystemExit(f"different runs: {sorted(set(before) ^ set(after))}")
        differ = [k for k in before if not torch.equal(before[k], after[k])]
        print(
            f"{len(before)} tensors, {len(differ)} not bit-identical{': ' + ', '.join(differ) if differ else ''}"
        )
        raise SystemExit(1 if differ else 0)
    torch.save(snapshot(), a.files[0])
    print(f"saved {a.files[0]}")


if __name__ == "__main__":
    main()
