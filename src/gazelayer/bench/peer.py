"""The peer a researcher would write instead of our NTF (issue 28): plain PyTorch, autograd and
Adam on the same eye NTF fits with (the accurate eye at :data:`gazelayer.decompose.FIT_CELL_PX`,
through the differentiable :meth:`gazelayer.layers.StackModel.perceive`), from the default start's
depth split (:func:`gazelayer.decompose.depth_split`), the objective Eq. 3, the patterns clamped to
[0, 1] after every step (projected Adam). Its steps are published like the planner's
(:class:`gazelayer.planner.Step`), so that ``time_to_quality`` times and judges both alike."""

from __future__ import annotations

from collections.abc import Iterator

import torch

from gazelayer import decompose, layers, planner, render
from gazelayer.focus import Mode
from gazelayer.scene import Scene

__all__ = ["ADAM_LR", "adam_steps"]

#: Adam's step size (transmittance per step): the best of 0.003, 0.01 and 0.03 on the two planes
#: at 96 px (iterations to within 1 dB of the converged PSNR)
ADAM_LR = 0.03


def adam_steps(
    plan: planner.Plan,
    scene: Scene,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    *,
    iterations: int,
    lr: float = ADAM_LR,
) -> Iterator[planner.Step]:
    """The peer's steps for a layered ``plan`` on ``scene``: the plan's focal stack rendered, the
    depth split (or ``init``, a ``(front, back)`` pair) as the first step, then ``iterations``
    Adam steps (learning rate ``lr``) on ``sum_n w_n mean((r_hat_n - r_n)^2)``, each published
    (its patterns copied)."""
    if plan.mode is not Mode.LAYERED:
        raise ValueError(f"plan must be layered, got {plan.mode}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations must be an int >= 0, got {iterations!r}")
    if not (isinstance(lr, float) and lr > 0):
        raise ValueError(f"lr must be a positive float, got {lr!r}")
    eye, hw = plan.display.eye, (scene.height, scene.width)
    front_hw = plan.display.front_hw(hw)
    stack = render.focal_stack(scene, plan.stack_dpt, eye)
    geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
    model = layers.StackModel.create(
        geometry, front_hw, hw, plan.stack_dpt, cell_px=decompose.FIT_CELL_PX, device=stack.device
    )
    if init is None:
        front, back = planner.depth_split_start(plan, scene)
    else:
        front, back = init
    yield planner.Step(1, 0, front, back, iterations == 0)
    weights = (plan.weights.to(stack) / stack[0].numel()).reshape(-1, 1, 1, 1)
    front, back = front.clone().requires_grad_(True), back.clone().requires_grad_(True)
    adam = torch.optim.Adam([front, back], lr=lr)
    for k in range(1, iterations + 1):
        adam.zero_grad(set_to_none=True)
        with torch.enable_grad():
            loss = (weights * (model.perceive(front, back) - stack).square()).sum()
            loss.backward()
        adam.step()
        with torch.no_grad():
            front.clamp_(0.0, 1.0)
            back.clamp_(0.0, 1.0)
        yield planner.Step(k + 1, k, front.detach().clone(), back.detach().clone(), k == iterations)
