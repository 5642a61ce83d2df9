import numpy as np
import pytest

from common.errors import ParamError
from common.obstacles import CircleObstacle, WallObstacle, pair_distance


def test_circle_distance_and_closest_point():
    o = CircleObstacle((1.0, 2.0), 0.1)
    assert o.distance(np.array([1.0, 3.0])) == pytest.approx(0.9)
    np.testing.assert_allclose(o.closest_point(np.array([1.0, 3.0])), [1.0, 2.1])
    assert o.distance(np.array([1.0, 2.0])) == pytest.approx(-0.1)


def test_wall_distance_and_closest_point():
    w = WallObstacle((0.0, 0.0), (2.0, 0.0), thickness=0.2)
    assert w.distance(np.array([1.0, 1.0])) == pytest.approx(0.9)
    np.testing.assert_allclose(w.closest_point(np.array([1.0, 1.0])), [1.0, 0.1])
    # beyond the end: distance to the end cap
    assert w.distance(np.array([3.0, 0.0])) == pytest.approx(0.9)


def test_pair_distance():
    a, b = CircleObstacle((0.0, 0.0), 0.1), CircleObstacle((2.0, 0.0), 0.2)
    assert pair_distance(a, b) == pytest.approx(1.7)
    w = WallObstacle((0.0, 1.0), (2.0, 1.0), thickness=0.1)
    assert pair_distance(a, w) == pytest.approx(0.85, abs=1e-9)


@pytest.mark.parametrize("make", [
    lambda: CircleObstacle((0.0, 0.0), 0.0),
    lambda: CircleObstacle((0.0, float("inf")), 0.1),
    lambda: WallObstacle((0.0, 0.0), (0.0, 0.0)),
    lambda: WallObstacle((0.0, 0.0), (1.0, 0.0), thickness=-1.0),
])
def test_bad_obstacles_are_refused(make):
    with pytest.raises(ParamError):
        make()
