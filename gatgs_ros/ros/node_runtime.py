"""Run one rclpy node on one persistent executor and shut down cleanly on SIGINT/SIGTERM.

A persistent executor per process matters: ``spin_until_future_complete`` builds a
throwaway executor per call and makes every service round trip an order of
magnitude slower.  rclpy turns SIGINT and SIGTERM into a context shutdown, which
ends ``spin`` with :class:`ExternalShutdownException`; both count as a clean stop.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class NodeExit(Exception):
    """Raised by a node to end the process with ``code`` after logging ``message``."""

    def __init__(self, code: int, message: str = ""):
        super().__init__(message)
        self.code = code


def run_node(factory, args=None) -> int:
    """Create the node with ``factory()``, spin it, and return the process exit code.

    The node may set ``exit_code`` and call ``request_stop()`` (see below) to end
    the spin from a callback, or raise :class:`NodeExit` from its constructor.
    """
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    node = None
    code = EXIT_OK
    try:
        node = factory()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, "stop_requested", False):
            executor.spin_once(timeout_sec=0.1)
        code = getattr(node, "exit_code", EXIT_OK)
    except NodeExit as err:
        if str(err):
            print(f"[FATAL] {err}", file=sys.stderr)
        code = err.code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = getattr(node, "exit_code", EXIT_OK) if node is not None else EXIT_OK
    finally:
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return code
