"""The executors of node_runtime: coroutine work runs the same on the classic and the events one.

rclpy 7.1.6's EventsExecutor drops coroutine callbacks; ``as_task`` and
``create_deferred_service`` are what the agent registers instead.  Each test
talks to itself inside one process, on a context of its own (conftest isolates
the domain).
"""

import time

import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from gatgs_msgs.msg import EpisodeStatus  # noqa: E402
from gatgs_msgs.srv import GetFeatures  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.task import Future  # noqa: E402

from gatgs_ros.ros.node_runtime import (  # noqa: E402
    EXECUTORS, NodeExit, as_task, create_deferred_service, make_executor,
)

HANG_GUARD_S = 30.0


def _spin_until(executor, done):
    end = time.monotonic() + HANG_GUARD_S
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert done(), "hung"


@pytest.mark.parametrize("kind", EXECUTORS)
def test_a_deferred_service_answers_once_its_awaited_value_is_there(kind, rclpy_context):
    """Check the answer waits for a value a timer supplies later, on either executor."""
    node = Node(f"deferred_{kind}", context=rclpy_context)
    executor = make_executor(kind, rclpy_context)
    executor.add_node(node)
    value = Future()
    asked = []

    async def serve(request, response):
        asked.append(int(request.step))
        response.step = int(request.step) + 100 + await value
        return response

    create_deferred_service(node, GetFeatures, "deferred_features", serve)
    timer = node.create_timer(0.2, lambda: value.done() or value.set_result(7))
    client = node.create_client(GetFeatures, "deferred_features")
    replies = []

    async def ask():
        while not client.service_is_ready():
            pause = Future()
            node.create_timer(0.02, lambda: pause.done() or pause.set_result(None))
            await pause
        for step in (1, 2):
            replies.append((await client.call_async(GetFeatures.Request(step=step))).step)

    executor.create_task(ask)
    try:
        _spin_until(executor, lambda: len(replies) == 2)
    finally:
        timer.cancel()
        executor.shutdown()
        node.destroy_node()
    assert asked == [1, 2]
    assert replies == [108, 109]


@pytest.mark.parametrize("kind", EXECUTORS)
def test_as_task_runs_a_coroutine_callback_to_its_end(kind, rclpy_context):
    """Check a coroutine subscription callback is run to completion, message by message."""
    node = Node(f"as_task_{kind}", context=rclpy_context)
    executor = make_executor(kind, rclpy_context)
    executor.add_node(node)
    finished = []

    async def on_status(msg):
        pause = Future()
        node.create_timer(0.01, lambda: pause.done() or pause.set_result(None))
        await pause
        finished.append(int(msg.step))

    node.create_subscription(EpisodeStatus, "as_task_status", as_task(node, on_status), 10)
    pub = node.create_publisher(EpisodeStatus, "as_task_status", 10)
    try:
        _spin_until(executor, lambda: pub.get_subscription_count() > 0)
        for step in range(3):
            pub.publish(EpisodeStatus(step=step))
        _spin_until(executor, lambda: len(finished) == 3)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert sorted(finished) == [0, 1, 2]


def test_an_unknown_executor_is_a_clear_refusal():
    """Check a misspelled executor is exit 2 naming the choices."""
    with pytest.raises(NodeExit) as err:
        make_executor("event")
    assert err.value.code == 2
    assert "single_threaded, events" in str(err.value) and "'event'" in str(err.value)


# A node whose construction gets a SIGINT inside a ``__del__`` (which swallows any
# exception raised there) and a SIGTERM later on; run_nodes must stop at once with
# exit 0 and tell the node.  Run in a process of its own: it installs signal handlers.
_SIGNAL_WHILE_MADE = r'''
import os, signal, sys
from rclpy.node import Node
from gatgs_ros.ros.node_runtime import run_nodes

class Garbage:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)

class Robot(Node):
    def __init__(self):
        super().__init__("signalled_while_made")
        self.executor_kind = sys.argv[1]
        Garbage()
        self.create_timer(0.5, lambda: None)
        os.kill(os.getpid(), signal.SIGTERM)

    def on_interrupt(self):
        print("interrupted")

def factory():
    return [Robot()]

sys.exit(run_nodes(factory))
'''


@pytest.mark.parametrize("kind", EXECUTORS)
def test_a_signal_while_the_nodes_are_made_stops_the_process(kind):
    """Check a signal during construction ends the run cleanly, never lost nor a crash."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _SIGNAL_WHILE_MADE, kind],
                          capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.split() == ["interrupted"], done.stdout + done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
