"""The gatgs_msgs interfaces survive a real publish/subscribe and a real service call."""

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from gatgs_msgs.msg import EpisodeStatus, RobotAction, RobotSense  # noqa: E402
from gatgs_msgs.srv import GetFeatures  # noqa: E402

WAIT_S = 20.0


def _spin_until(executor, predicate, timeout=WAIT_S):
    import time
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def _round_trip(context, msg_type, topic, message):
    node = rclpy.create_node("roundtrip", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = []
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(msg_type, topic, received.append, qos)
    pub = node.create_publisher(msg_type, topic, qos)
    assert _spin_until(executor, lambda: pub.get_subscription_count() > 0)
    pub.publish(message)
    assert _spin_until(executor, lambda: received)
    executor.shutdown()
    node.destroy_node()
    return received[0]


def test_robot_sense_round_trip(rclpy_context):
    msg = RobotSense(step=7, robot_id=3, row=4, col=5, fov_height=3, fov_width=3,
                     fov_obstacles=[0, 1, 0, 0, 0, 0, 1, 1, 1], visible_ids=[1, 9],
                     visible_drow=[-1, 2], visible_dcol=[0, -3], deadline_s=0.5,
                     final=True)
    got = _round_trip(rclpy_context, RobotSense, "/test/sense", msg)
    assert got == msg
    assert list(got.visible_ids) == [1, 9]


def test_robot_action_round_trip(rclpy_context):
    msg = RobotAction(step=2, robot_id=1, action=3, preferences=[3, 1, 4, 0, 2],
                      mode=RobotAction.MODE_EXPERT, received_from=[4, 5], requests_sent=3,
                      requests_failed=1, requests_timed_out=1, served_to=[0, 7], decide_s=0.25,
                      instance_id="abc")
    got = _round_trip(rclpy_context, RobotAction, "/test/action", msg)
    assert got == msg and list(got.preferences) == [3, 1, 4, 0, 2]


def test_episode_status_round_trip(rclpy_context):
    msg = EpisodeStatus(state=EpisodeStatus.STATE_SUCCESS, step=12, time_limit=30,
                        num_agents=10, agents_at_goal=10, message="done")
    assert _round_trip(rclpy_context, EpisodeStatus, "/test/status", msg) == msg


def test_get_features_service_call(rclpy_context):
    node = rclpy.create_node("features", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)

    def serve(request, response):
        response.ok = True
        response.step = request.step
        response.robot_id = 8
        response.features = [float(request.requester_id), 0.5, -1.25]
        return response

    node.create_service(GetFeatures, "/robot_8/get_features", serve)
    client = node.create_client(GetFeatures, "/robot_8/get_features")
    assert _spin_until(executor, client.service_is_ready)
    future = client.call_async(GetFeatures.Request(step=4, requester_id=2))
    assert _spin_until(executor, future.done)
    reply = future.result()
    assert reply.ok and reply.step == 4 and reply.robot_id == 8
    assert list(reply.features) == [2.0, 0.5, -1.25]
    executor.shutdown()
    node.destroy_node()
