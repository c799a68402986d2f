"""The one rclpy workaround still works: a vetted call swaps rclpy's pending future.

If rclpy renames ``Client._pending_requests`` or ``Client._lock``, ``vetted_call``
falls back to the plain future (a refused reply then fails the request instead of
being waited past); this test fails loudly so the fallback is never silent.
"""

import time

import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from gatgs_msgs.srv import GetFeatures  # noqa: E402
from gatgs_ros.ros.vetted_call import VettedFuture, vetted_call  # noqa: E402


def _spin_until(executor, done, timeout=20.0):
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return done()


def test_vetted_call_swaps_the_pending_future_and_filters_replies(rclpy_context):
    node = rclpy.create_node("vetted", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)

    def answer(request, response):
        response.ok, response.step = True, request.step
        return response

    node.create_service(GetFeatures, "/vetted_test/get_features", answer)
    client = node.create_client(GetFeatures, "/vetted_test/get_features")
    try:
        assert _spin_until(executor, client.service_is_ready)
        # the private API the workaround relies on
        assert isinstance(getattr(client, "_pending_requests", None), dict)
        assert getattr(client, "_lock", None) is not None
        good = vetted_call(client, GetFeatures.Request(step=3), lambda r: r.step == 3)
        assert isinstance(good, VettedFuture)
        assert _spin_until(executor, good.done) and good.result().step == 3
        # an answer the check refuses never completes the future
        refused = vetted_call(client, GetFeatures.Request(step=4), lambda r: False)
        assert isinstance(refused, VettedFuture)
        _spin_until(executor, refused.done, timeout=1.0)
        assert not refused.done()
    finally:
        executor.shutdown()
        node.destroy_node()
