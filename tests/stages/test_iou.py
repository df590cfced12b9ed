"""Rotated BEV / 3D IoU on the CPU against hand-worked cases and an independent polygon clipper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delis.evaluate.iou import (bev_corners, bev_gap_pairs, bev_intersection_pairs, bev_iou, bev_iou_pairs,
                                image_iou, iou3d, iou3d_pairs, nearest_gaps)


def _clip_reference(subject, clip):
    """Sutherland-Hodgman in plain Python (independent of the vectorised code), CCW polygons."""
    def inside(p, a, b):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0

    def cut(p, q, a, b):
        x1, y1, x2, y2 = p[0], p[1], q[0], q[1]
        x3, y3, x4, y4 = a[0], a[1], b[0], b[1]
        den = (x1 - x2) * (y3 - y4) - (y1 - y2) * (x3 - x4)
        t = ((x1 - x3) * (y3 - y4) - (y1 - y3) * (x3 - x4)) / den
        return (x1 + t * (x2 - x1), y1 + t * (y2 - y1))

    out = [tuple(v) for v in subject]
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        inp, out = out, []
        for j in range(len(inp)):
            p, q = inp[j - 1], inp[j]
            if inside(q, a, b):
                if not inside(p, a, b):
                    out.append(cut(p, q, a, b))
                out.append(q)
            elif inside(p, a, b):
                out.append(cut(p, q, a, b))
        if not out:
            return 0.0
    return 0.5 * abs(sum(out[i - 1][0] * out[i][1] - out[i][0] * out[i - 1][1] for i in range(len(out))))


def test_hand_worked_bev_cases():
    sq = [0, 0, 2, 2, 0]
    # shifted 1 m along x: overlap 1 x 2 = 2 m^2, union 4 + 4 - 2 = 6 -> 1/3
    assert bev_iou([sq], [[1, 0, 2, 2, 0]])[0, 0] == pytest.approx(1 / 3)
    # identical: 1 (shared edges counted once)
    assert bev_iou([sq], [sq])[0, 0] == pytest.approx(1.0)
    # shifted along its own axis: edges collinear, same direction: overlap 1.5 x 2 = 3, union 5 -> 0.6
    assert bev_iou([sq], [[0.5, 0, 2, 2, 0]])[0, 0] == pytest.approx(0.6)
    # touching along an edge (opposite-direction collinear edges cancel): 0
    assert bev_iou([sq], [[2, 0, 2, 2, 0]])[0, 0] == pytest.approx(0.0, abs=1e-12)
    # disjoint: 0
    assert bev_iou([sq], [[5, 5, 2, 2, 0.3]])[0, 0] == 0.0
    # contained 1 x 1 in 2 x 2 (turned 0.7 rad its corners reach 0.705 m from its centre): 1 / 4
    assert bev_iou([sq], [[0.1, -0.2, 1, 1, 0.7]])[0, 0] == pytest.approx(0.25)
    # a square and itself turned 45 deg: a regular octagon of apothem 1, area 8 tan(22.5 deg)
    # = 8 (sqrt2 - 1); IoU = 8(sqrt2-1) / (8 - 8(sqrt2-1)) = 1 / sqrt2
    inter = bev_intersection_pairs(np.array([sq]), np.array([[0, 0, 2, 2, math.pi / 4]]))[0]
    assert inter == pytest.approx(8 * (math.sqrt(2) - 1))
    assert bev_iou([sq], [[0, 0, 2, 2, math.pi / 4]])[0, 0] == pytest.approx(1 / math.sqrt(2))
    # yaw by pi is the same rectangle
    assert bev_iou([[3, 4, 4, 1.8, 0.4]], [[3, 4, 4, 1.8, 0.4 + math.pi]])[0, 0] == pytest.approx(1.0)
    # a car-sized box turned 90 deg about its centre: overlap 1.8 x 1.8, union 2*7.2 - 3.24
    assert bev_iou([[0, 0, 4, 1.8, 0]], [[0, 0, 4, 1.8, math.pi / 2]])[0, 0] == pytest.approx(
        3.24 / (14.4 - 3.24))


def test_3d_hand_worked():
    a = [0, 0, 0, 2, 2, 2, 0]
    # half a height up: volume overlap 2*2*1 = 4, union 8 + 8 - 4 = 12 -> 1/3
    assert iou3d([a], [[0, 0, 1, 2, 2, 2, 0]])[0, 0] == pytest.approx(1 / 3)
    # shifted 1 m in x and 1 m in z: overlap 1 x 2 x 1 = 2 m^3, union 8 + 8 - 2 = 14 -> 1/7
    assert iou3d([a], [[1, 0, 1, 2, 2, 2, 0]])[0, 0] == pytest.approx(1 / 7)
    # above it: 0
    assert iou3d([a], [[0, 0, 2.5, 2, 2, 2, 0]])[0, 0] == 0.0
    # over a's volume (criterion 0): a 1x1x1 box inside -> 1
    assert iou3d_pairs(np.array([[0, 0, 0, 1, 1, 1, 0.3]]), np.array([a]), criterion=0)[0] == pytest.approx(1.0)


def test_random_pairs_match_reference_clipper():
    rng = np.random.default_rng(0)
    n = 400
    a = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(0.3, 5, n),
                         rng.uniform(0.3, 3, n), rng.uniform(-math.pi, math.pi, n)])
    b = np.column_stack([a[:, 0] + rng.normal(0, 1, n), a[:, 1] + rng.normal(0, 1, n),
                         rng.uniform(0.3, 5, n), rng.uniform(0.3, 3, n), rng.uniform(-math.pi, math.pi, n)])
    # a quarter of the pairs with the same yaw, so parallel/collinear edges are exercised too
    b[: n // 4, 4] = a[: n // 4, 4]
    b[n // 8: n // 4, 0] = a[n // 8: n // 4, 0]
    got = bev_intersection_pairs(a, b)
    ca, cb = bev_corners(a), bev_corners(b)
    ref = np.array([_clip_reference(ca[i].tolist(), cb[i].tolist()) for i in range(n)])
    np.testing.assert_allclose(got, ref, atol=1e-9)
    assert (ref > 0).sum() > n // 2  # most pairs really overlap, so the comparison means something


def test_matrix_shapes_and_symmetry():
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(0, 5, (5, 2)), rng.uniform(1, 4, (5, 2)), rng.uniform(-3, 3, 5)])
    b = np.column_stack([rng.uniform(0, 5, (3, 2)), rng.uniform(1, 4, (3, 2)), rng.uniform(-3, 3, 3)])
    m = bev_iou(a, b)
    assert m.shape == (5, 3)
    np.testing.assert_allclose(m, bev_iou(b, a).T, atol=1e-12)
    assert bev_iou(a, np.zeros((0, 5))).shape == (5, 0)
    np.testing.assert_allclose(bev_iou_pairs(a[:3], b), np.diag(m[:3]), atol=1e-12)


def test_image_iou():
    # 10x10 boxes offset by 5 px in x: 50 / (100 + 100 - 50) = 1/3; over a's area: 1/2
    assert image_iou([[0, 0, 10, 10]], [[5, 0, 15, 10]])[0, 0] == pytest.approx(1 / 3)
    assert image_iou([[0, 0, 10, 10]], [[5, 0, 15, 10]], criterion=0)[0, 0] == pytest.approx(0.5)
    assert image_iou([[0, 0, 10, 10]], [[10, 0, 15, 10]])[0, 0] == 0.0


def test_bev_gaps_hand_worked():
    a = np.array([[0, 0, 2, 1, 0]] * 5, float)
    b = np.array([
        [3, 0, 2, 1, 0],                 # end to end, 1 m apart
        [0, 2, 2, 1, 0],                 # side by side, 1 m apart
        [0.5, 0, 1, 0.5, 0],             # inside: overlap
        [2, 0, 2, 1, 0],                 # touching ends
        [0, 0, 0.5, 0.5, 0.3],           # wholly inside, no edge crossing
    ])
    np.testing.assert_allclose(bev_gap_pairs(a, b), [1, 1, 0, 0, 0], atol=1e-12)
    # a corner of a 45-degree box towards a side: the gap is from that corner to the side
    c = np.array([[0, 3, 2 * math.sqrt(0.5), 2 * math.sqrt(0.5), math.pi / 4]])
    np.testing.assert_allclose(bev_gap_pairs(a[:1], c), [3 - 1 - 0.5], atol=1e-12)
    # symmetric, and the contained box either way round
    np.testing.assert_allclose(bev_gap_pairs(b, a), bev_gap_pairs(a, b), atol=1e-12)


def test_bev_gaps_against_sampled_edges():
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(-3, 3, (200, 2)), rng.uniform(0.3, 4, (200, 2)), rng.uniform(-3, 3, 200)])
    b = np.column_stack([rng.uniform(-3, 3, (200, 2)), rng.uniform(0.3, 4, (200, 2)), rng.uniform(-3, 3, 200)])
    got = bev_gap_pairs(a, b)
    t = np.linspace(0, 1, 401)[:, None]
    for k in range(200):
        A, B = bev_corners(a[k:k + 1])[0], bev_corners(b[k:k + 1])[0]
        pa = np.concatenate([A[i] + t * (A[(i + 1) % 4] - A[i]) for i in range(4)])
        pb = np.concatenate([B[i] + t * (B[(i + 1) % 4] - B[i]) for i in range(4)])
        if bev_intersection_pairs(a[k:k + 1], b[k:k + 1])[0] > 0:
            assert got[k] == 0
        else:
            sampled = np.linalg.norm(pa[:, None] - pb[None], axis=-1).min()
            assert got[k] <= sampled + 1e-9 and got[k] >= sampled - 0.02


def test_nearest_gaps():
    boxes = np.array([[0, 0, 2, 1, 0], [3, 0, 2, 1, 0], [10, 0, 1, 1, 0]], float)
    np.testing.assert_allclose(nearest_gaps(boxes), [1, 1, 5.5])
    assert np.isinf(nearest_gaps(boxes[:1])).all() and nearest_gaps(np.zeros((0, 5))).shape == (0,)
