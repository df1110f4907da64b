import numpy as np
import pytest
import torch

from models.config import OccupancyNetConfig
from models.occupancy_net import OccupancyNet
from models.point_sets import as_point_mask, hash_subsample, knn, knn_tree

TINY = OccupancyNetConfig(k=8, surface_points=2048, local_width=16, local_heads=2, local_layers=1,
                          global_points=256, global_width=16, point_width=16, history_width=16,
                          head_width=32, knn_chunk=64)


def test_knn_matches_brute_force_and_respects_the_mask():
    generator = torch.Generator().manual_seed(0)
    queries = torch.rand(2, 50, 3, generator=generator, dtype=torch.float64)
    points = torch.rand(2, 40, 3, generator=generator, dtype=torch.float64)
    mask = torch.rand(2, 40, generator=generator) < 0.7
    offsets, found = knn(queries, points, mask, k=5, chunk=16)
    for b in range(2):
        valid = points[b][mask[b]]
        for q in range(50):
            distance = (queries[b, q] - valid).norm(dim=1)
            expected = distance.sort().values[:5]
            ours = offsets[b, q].norm(dim=1).sort().values
            torch.testing.assert_close(ours, expected)
    assert found.all()
    # Fewer valid points than k: the extra slots are marked and zero.
    few = torch.zeros(2, 40, dtype=torch.bool)
    few[:, :3] = True
    offsets, found = knn(queries, points, few, k=5)
    assert found[..., :3].all() and not found[..., 3:].any()
    assert offsets[..., 3:, :].abs().max() == 0


def _by_distance(offsets, found):
    distance = offsets.norm(dim=-1).masked_fill(~found, float("inf"))
    order = distance.argsort(dim=-1)
    return torch.gather(offsets, 2, order[..., None].expand_as(offsets)), torch.gather(found, 2, order)


def test_the_kd_tree_knn_finds_the_brute_force_neighbours():
    generator = torch.Generator().manual_seed(1)
    queries = torch.rand(3, 200, 3, generator=generator)
    points = torch.rand(3, 300, 3, generator=generator)
    mask = torch.rand(3, 300, generator=generator) < 0.6
    mask[1, 4:] = False                 # fewer valid points than k
    mask[2] = False                     # an empty cloud
    for k in (1, 8):
        expected, expected_found = _by_distance(*knn(queries, points, mask, k, chunk=64))
        ours, ours_found = _by_distance(*knn_tree(queries, points, mask, k))
        assert torch.equal(ours_found, expected_found)
        torch.testing.assert_close(ours, expected, rtol=0, atol=1e-6)
    assert not knn_tree(queries, points, mask, 8)[1][2].any()


def test_the_occupancy_forward_with_the_tree_knn_equals_the_cdist_one(monkeypatch):
    from dataclasses import replace

    import models.occupancy_net as occupancy_net

    calls = []
    monkeypatch.setattr(occupancy_net, "knn_tree", lambda *args: calls.append(1) or knn_tree(*args))
    torch.manual_seed(0)
    net = OccupancyNet(TINY).eval()
    tree = OccupancyNet(replace(TINY, knn="tree")).eval()
    tree.load_state_dict(net.state_dict())
    query, surface = torch.rand(2, 150, 3), torch.rand(2, 500, 3)
    counts, history = torch.tensor([500, 37]), torch.rand(2, 150, TINY.history_features)
    with torch.no_grad():
        torch.testing.assert_close(tree(query, surface, counts, history), net(query, surface, counts, history),
                                   rtol=0, atol=1e-5)
    assert len(calls) == TINY.num_scales          # the tree net searched with the tree, the other did not
    with pytest.raises(Exception, match="models.occupancy.knn"):
        replace(TINY, knn="ball").validate()


def test_hash_subsample_is_order_free_and_keeps_the_right_count():
    points = torch.rand(1, 1000, 3)
    mask = torch.ones(1, 1000, dtype=torch.bool)
    mask[0, 900:] = False
    chosen, kept = hash_subsample(points, mask, 4)
    assert int(kept.sum()) == 225
    permutation = torch.randperm(1000)
    chosen2, kept2 = hash_subsample(points[:, permutation], mask[:, permutation], 4)
    a = {tuple(p) for p in chosen[0][kept[0]].tolist()}
    b = {tuple(p) for p in chosen2[0][kept2[0]].tolist()}
    assert a == b
    valid_set = {tuple(p) for p in points[0, :900].tolist()}
    assert a <= valid_set


def test_counts_and_bool_masks_agree():
    counts = torch.tensor([3, 0, 5])
    mask = as_point_mask(counts, 5)
    assert mask.tolist() == [[1, 1, 1, 0, 0], [0] * 5, [1] * 5]
    with pytest.raises(ValueError, match="counts"):
        as_point_mask(torch.tensor([6, 0, 0]), 5)
    with pytest.raises(ValueError, match="surface_mask"):
        as_point_mask(torch.ones(3, 4, dtype=torch.bool), 5)


def test_output_range_and_order_invariance_and_padding_invariance():
    torch.manual_seed(0)
    net = OccupancyNet(TINY).eval()
    query = torch.rand(2, 100, 3) * 2 - 1
    surface = torch.rand(2, 300, 3) * 2 - 1
    history = torch.randn(2, 100, 64)
    counts = torch.tensor([300, 120])
    with torch.no_grad():
        out = net(query, surface, counts, history)
        assert out.shape == (2, 100) and out.dtype == torch.float32
        assert (out >= 0).all() and (out <= 1).all()
        permutation = torch.randperm(300)
        mask = as_point_mask(counts, 300)
        shuffled = net(query, surface[:, permutation], mask[:, permutation], history)
        torch.testing.assert_close(shuffled, out, atol=1e-5, rtol=1e-5)
        # Padding points beyond the count change nothing.
        padded = surface.clone()
        padded[1, 120:] = 99.0
        torch.testing.assert_close(net(query, padded, counts, history), out, atol=1e-5, rtol=1e-5)
        # Query order is equivariant.
        order = torch.randperm(100)
        torch.testing.assert_close(net(query[:, order], surface, counts, history[:, order]),
                                   out[:, order], atol=1e-5, rtol=1e-5)
        # An empty cloud still gives finite outputs in range.
        empty = net(query, surface, torch.tensor([0, 0]), history)
        assert torch.isfinite(empty).all()
        # ... and so does a cloud with no points at all, identically.
        none = net(query, surface[:, :0], torch.tensor([0, 0]), history)
        torch.testing.assert_close(none, empty)


def test_bad_history_shape_is_refused():
    net = OccupancyNet(TINY)
    with pytest.raises(ValueError, match="history_features"):
        net(torch.rand(1, 4, 3), torch.rand(1, 5, 3), torch.tensor([5]), torch.rand(1, 4, 16))


def box_surface(low, high, count, generator):
    """Points uniformly on the faces of an axis-aligned box (by face area)."""
    low, high = np.asarray(low), np.asarray(high)
    extent = high - low
    areas = np.array([extent[1] * extent[2], extent[0] * extent[2], extent[0] * extent[1]])
    rng = np.random.default_rng(generator)
    axis = rng.choice(3, size=count, p=areas / areas.sum())
    side = rng.integers(0, 2, size=count)
    points = low + rng.random((count, 3)) * extent
    points[np.arange(count), axis] = np.where(side, high[axis], low[axis])
    return torch.tensor(points, dtype=torch.float32)


def test_learning_fits_a_box_occupancy_from_its_surface():
    """Held-out queries of a box reach IoU > 0.8 (occupancy > 0.5 vs inside)."""
    torch.manual_seed(0)
    low, high = np.array([-0.35, -0.25, -0.2]), np.array([0.3, 0.3, 0.25])
    surface = box_surface(low, high, 1500, 0)[None]
    counts = torch.tensor([1500])
    net = OccupancyNet(TINY)
    optimiser = torch.optim.Adam(net.parameters(), lr=3e-3)
    generator = torch.Generator().manual_seed(1)
    lows, highs = torch.tensor(low, dtype=torch.float32), torch.tensor(high, dtype=torch.float32)

    def inside(q):
        return ((q >= lows) & (q <= highs)).all(dim=-1).float()

    for _ in range(150):
        query = (torch.rand(1, 512, 3, generator=generator) * 1.2 - 0.6)
        prediction = net(query, surface, counts, torch.zeros(1, 512, 64))
        loss = ((prediction - inside(query)) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    held_out = torch.rand(1, 4000, 3, generator=torch.Generator().manual_seed(123)) * 1.2 - 0.6
    with torch.no_grad():
        predicted = net.eval()(held_out, surface, counts, torch.zeros(1, 4000, 64)) > 0.5
    truth = inside(held_out) > 0.5
    iou = (predicted & truth).sum().item() / (predicted | truth).sum().item()
    print(f"held-out IoU = {iou:.3f}")
    assert iou > 0.8, iou


def test_query_chunking_does_not_change_the_output():
    from dataclasses import replace
    torch.manual_seed(4)
    net = OccupancyNet(replace(TINY, knn_chunk=4096)).eval()
    chunked = OccupancyNet(replace(TINY, knn_chunk=7)).eval()
    chunked.load_state_dict(net.state_dict())
    query, surface, history = torch.rand(1, 50, 3), torch.rand(1, 80, 3), torch.randn(1, 50, 64)
    with torch.no_grad():
        torch.testing.assert_close(chunked(query, surface, torch.tensor([80]), history),
                                   net(query, surface, torch.tensor([80]), history))
