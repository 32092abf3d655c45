"""The point-cloud path: the depth camera's points lie on the scene's obstacles, and voxel boxes
built from them stand where the exact geometry is."""

import fcl
import numpy as np
import pytest

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.pointcloud import depth_points, point_cloud_world
from ppc_gym.tasks import load_task


@pytest.fixture(scope="module")
def shelf():
    task = load_task("case2")
    points = depth_points(task.scene, task.joints, task.start)
    return task, points


def _distance_to_obstacles(world: CollisionWorld, p) -> float:
    probe = fcl.CollisionObject(fcl.Sphere(1e-4), fcl.Transform(np.eye(3), p))
    data = fcl.DistanceData()
    world.manager.distance(probe, data, fcl.defaultDistanceCallback)
    return data.result.min_distance


def test_depth_points_lie_on_the_obstacles(shelf):
    task, points = shelf
    assert len(points) > 1000
    exact = CollisionWorld(task.scene, task.joints)
    sample = points[np.random.default_rng(0).choice(len(points), 200, replace=False)]
    distances = np.array([_distance_to_obstacles(exact, p) for p in sample])
    assert np.percentile(distances, 95) < 0.01  # depth quantisation at up to 2 m: millimetres


def test_empty_cloud_is_a_clear_error():
    task = load_task("case2")
    with pytest.raises(ValueError, match="empty"):
        point_cloud_world(task.scene, task.joints, np.zeros((0, 3)))
