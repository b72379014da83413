"""The accurate eye's workspaces (issue 28): reused scratch buffers give the values of fresh
allocation, bit for bit, and never carry one call's data into the next."""

import threading

import torch

from gazelayer import layers
from gazelayer.layers import Layer, LayerGeometry
from gazelayer.layers.accurate import AccurateSampler
from gazelayer.layers.workspace import Workspace

FOV = 0.05
GEO = LayerGeometry(1.3, 1.0, FOV)
FOCUS = [1.0, 1.15, 1.3, 1.6]  # back in focus, both moving, front in focus, both moving


def _model(size=32):
    return layers.StackModel.create(GEO, (size // 2, size // 2), (size, size), FOCUS)


def _fresh(model):
    """The same model's sampler with a new, empty workspace (fresh allocation)."""
    s = model.sampler
    return AccurateSampler(s.grid, s.slices, s.front_hw, s.starts, s.counts, s.keep)


def _inputs(seed, size=32, channels=3):
    g = torch.Generator().manual_seed(seed)
    front = torch.rand(channels, size // 2, size // 2, generator=g)
    back = torch.rand(channels, size, size, generator=g)
    y = torch.rand(2, len(FOCUS), channels, size, size, generator=g)
    return front, back, y


def test_the_accurate_sampler_has_a_workspace_that_a_second_call_reuses():
    model = _model()
    front, back, _ = _inputs(0)
    model.perceive(front, back)
    held = model.sampler.workspace.nbytes()
    assert held > 0
    model.perceive(front, back)
    assert model.sampler.workspace.nbytes() == held


def test_reused_workspaces_equal_fresh_allocation_bit_for_bit():
    model = _model()
    sampler = model.sampler
    assert sampler.n_views == (1, 3, 1, 6)  # one layer in focus, and pupil cells with both moving
    for seed in range(3):  # the same workspace over different inputs
        front, back, y = _inputs(seed)
        fresh = _fresh(model)
        assert torch.equal(sampler.perceive(front, back), fresh.perceive(front, back))
        for layer, fixed in ((Layer.FRONT, back), (Layer.BACK, front)):
            for per_slice in (False, True):
                got = sampler.adjoint(layer, fixed, y, per_slice)
                assert torch.equal(got, _fresh(model).adjoint(layer, fixed, y, per_slice))


def test_a_workspace_never_leaks_one_call_into_the_next():
    """Results do not alias the workspace, and a call after one with other inputs (other sizes
    of the adjoint's stacks, a constant layer) gives what a fresh sampler gives."""
    model = _model()
    s = model.sampler
    front, back, y = _inputs(1)
    first = s.perceive(front, back)
    kept = first.clone()
    adj = s.adjoint(Layer.BACK, front, y, False)
    adj_kept = adj.clone()
    front2, back2, y2 = _inputs(2)
    s.perceive(front2, back2)
    s.adjoint(Layer.BACK, front2, y2[:1], True)  # another stack count: buffers of other shapes
    assert torch.equal(first, kept) and torch.equal(adj, adj_kept)  # earlier results untouched
    flat = torch.ones_like(front)
    assert torch.equal(s.perceive(flat, back2), _fresh(model).perceive(flat, back2))
    assert torch.equal(s.perceive(front, back), kept)
    assert torch.equal(s.adjoint(Layer.BACK, front, y, False), adj_kept)


def test_kept_views_are_not_workspace_buffers():
    model = _model()
    front, back, y = _inputs(3)
    views = model.layer_views(Layer.BACK, back)
    before = model.perceive_views(model.layer_views(Layer.FRONT, front), views).clone()
    model.perceive(*_inputs(4)[:2])  # writes the workspace
    model.adjoint(Layer.FRONT, back, y)
    assert torch.equal(model.perceive_views(model.layer_views(Layer.FRONT, front), views), before)


def test_threads_get_their_own_buffers():
    model = _model()
    front, back, _ = _inputs(5)
    want = _fresh(model).perceive(front, back)
    got = []

    def work():
        for _ in range(3):
            got.append(torch.equal(model.perceive(front, back), want))

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == [True] * 9


def test_workspace_get_replaces_a_buffer_of_another_shape_or_dtype():
    ws = Workspace()
    like = torch.zeros(2)
    a, fresh = ws.get(("x",), (4, 4), like)
    assert fresh and a.shape == (4, 4)
    b, fresh = ws.get(("x",), (4, 4), like)
    assert not fresh and b.data_ptr() == a.data_ptr()
    c, fresh = ws.get(("x",), (4, 5), like)
    assert fresh and c.shape == (4, 5)
    d, fresh = ws.get(("x",), (4, 5), like, torch.float64)
    assert fresh and d.dtype == torch.float64
    ws.clear()
    assert ws.nbytes() == 0
