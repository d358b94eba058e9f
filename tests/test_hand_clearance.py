"""The hand's collision boxes read from the robot, and the descent test against scene points."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from graspenvs.hand_clearance import descent_hits, hand_boxes, held_contact_height


def test_the_hand_boxes_span_the_panda_hand_in_the_tcp_frame(small_env):
    small_env.reset(seed=0)
    boxes = hand_boxes(small_env.unwrapped.agent)
    low = np.min([b[0] for b in boxes], axis=0)
    high = np.max([b[1] for b in boxes], axis=0)
    # the hand body is 21 cm along the closing axis (y) and 6 cm across (x; the wrist link 9 cm), and all
    # of it lies behind the finger tips (TCP +z is the approach direction), the wrist 16 cm behind
    assert 0.095 < -low[1] < 0.115 and 0.095 < high[1] < 0.115, (low, high)
    assert 0.03 < high[0] < 0.05 and 0.03 < -low[0] < 0.05, (low, high)
    assert 0.0 < high[2] < 0.02 and -0.17 < low[2] < -0.15, (low, high)


def test_a_descent_hits_the_points_under_the_hand_and_not_those_beside_it():
    boxes = [(np.array([-0.03, -0.10, -0.13]), np.array([0.03, 0.10, -0.04]))]  # a hand body, TCP frame
    top_down = np.diag([1.0, -1.0, -1.0])  # TCP +z points down, y along world -y
    release = np.array([0.0, 0.0, 0.05])
    # a can top 10 cm tall, 8 cm beside the release along the closing axis: under the hand on the way down
    can = np.array([[0.0, 0.08, 0.10], [0.01, 0.07, 0.10]])
    assert descent_hits(can, boxes, top_down, release, 0.15) == 2
    quarter = Rotation.from_euler("z", 90, degrees=True).as_matrix() @ top_down
    assert descent_hits(can, boxes, quarter, release, 0.15) == 0
    # a point lower than the hand's lowest box at the release is never reached
    assert descent_hits(np.array([[0.0, 0.08, 0.02]]), boxes, top_down, release, 0.15) == 0
    assert descent_hits(np.zeros((0, 3)), boxes, top_down, release, 0.15) == 0


def test_the_held_object_meets_a_neighbour_top_at_the_height_it_hangs_above_it():
    top_down = np.diag([1.0, -1.0, -1.0])  # TCP +z points down, y along world -y
    # a mug held by its rim: a 6 cm block of points 2–10 cm below the TCP (TCP +z is down) and 4 cm to
    # its world +x side
    g = np.stack(np.meshgrid(*[np.linspace(-0.03, 0.03, 7)] * 2, np.linspace(0.02, 0.10, 9)), axis=-1).reshape(-1, 3)
    mug = g + [0.04, 0.0, 0.0]
    # a neighbour's top 12 cm high, 7 cm along +x: the mug's bottom (TCP − 10 cm) comes within the 1 cm
    # margin of it when the TCP is 12 + 1 + 10 = 23 cm high, i.e. 11 cm above the release (12 cm)
    top = np.array([[0.07, 0.0, 0.12]])
    release = np.array([0.0, 0.0, 0.12])
    h = held_contact_height(top, mug, top_down, release, 0.15)
    assert h is not None and abs(h - 0.11) < 1e-6, h
    # the highest contact counts: a lower point in the way as well does not change it
    assert held_contact_height(np.vstack([top, [[0.05, 0.0, 0.05]]]), mug, top_down, release, 0.15) == h
    # held the other way round (hand turned 180° about z) the mug hangs on the −x side: clear
    half = Rotation.from_euler("z", 180, degrees=True).as_matrix() @ top_down
    assert held_contact_height(top, mug, half, release, 0.15) is None
    # nothing to meet, or nothing held
    assert held_contact_height(np.zeros((0, 3)), mug, top_down, release, 0.15) is None
    assert held_contact_height(top, np.zeros((0, 3)), top_down, release, 0.15) is None


def test_points_of_several_objects_are_theirs_together(small_env):
    small_env.reset(seed=0)
    base = small_env.unwrapped
    cloud = base.last_pointcloud
    objects = base.on_table()[:3]
    together = base.points_of(objects, cloud)
    one_by_one = [base.points_of(i, cloud) for i in objects]
    assert len(together) == sum(map(len, one_by_one)) > 0
    assert np.allclose(np.sort(together, axis=0), np.sort(np.concatenate(one_by_one), axis=0))
