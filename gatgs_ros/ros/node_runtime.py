"""Run one rclpy node on one persistent executor and shut down cleanly on SIGINT/SIGTERM.

A persistent executor per process matters: ``spin_until_future_complete`` builds a
throwaway executor per call and makes every service round trip an order of
magnitude slower.  rclpy turns SIGINT and SIGTERM into a context shutdown, which
ends ``spin`` with :class:`ExternalShutdownException`; both count as a clean stop.
"""

from __future__ import annotations

import contextlib
import signal
import sys

import rclpy
from rclpy import signals as rclpy_signals
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation

RCLError = rclpy_implementation.RCLError  # as rclpy's own modules name it

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class NodeExit(Exception):
    """Raised by a node to end the process with ``code`` after logging ``message``."""

    def __init__(self, code: int, message: str = ""):
        super().__init__(message)
        self.code = code


@contextlib.contextmanager
def signals_stop_at_once():
    """Make SIGINT and SIGTERM stop the process at once while the nodes are being made.

    rclpy's handlers only shut the context down, so a signal that comes while an
    agent imports torch and loads its model would wait for all of that (seconds
    per process when several share a core).  Inside this block a signal raises
    ``KeyboardInterrupt``; rclpy's handlers are put back after it.
    """
    def stop(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    options = rclpy_signals.get_current_signal_handlers_options()
    rclpy_signals.uninstall_signal_handlers()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)
    try:
        yield
    finally:
        # rclpy's handlers chain to the Python handlers they find.  Leaving
        # ``stop`` in place (not SIGTERM's default, which killed the process
        # with -15 when a signal came right after the swap back) makes a later
        # signal shut the context down and end the spin cleanly.
        rclpy_signals.install_signal_handlers(options)


def run_node(factory, args=None) -> int:
    """Create the node with ``factory()``, spin it, and return the process exit code.

    The node may set ``exit_code`` and ``stop_requested`` to end the spin from a
    callback, or raise :class:`NodeExit` from its constructor.
    """
    return run_nodes(lambda: [factory()], args=args)


def run_nodes(factory, args=None) -> int:
    """Spin the nodes ``factory()`` returns on one executor; return the exit code.

    Several robots can share a process this way.  The spin ends when any node sets
    ``stop_requested``; the exit code is the largest ``exit_code`` of the nodes.
    ``factory`` may also return a single node.  A node with an ``on_interrupt()``
    method has it called when a signal ended the spin (e.g. to save a partial
    result); it may set ``exit_code``.
    """
    try:
        rclpy.init(args=args)
    except RCLError as err:  # e.g. a --params-file that is missing or not YAML
        print(f"[FATAL] bad ROS arguments: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    executor = SingleThreadedExecutor()
    nodes = []
    code = EXIT_OK

    def exit_code():
        return max((getattr(n, "exit_code", EXIT_OK) for n in nodes), default=EXIT_OK)

    def interrupted():
        for node in nodes:
            if hasattr(node, "on_interrupt"):
                node.on_interrupt()

    try:
        with signals_stop_at_once():
            made = factory()
        nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        for node in nodes:
            executor.add_node(node)
        while rclpy.ok() and not any(getattr(n, "stop_requested", False) for n in nodes):
            executor.spin_once(timeout_sec=0.1)
        if not rclpy.ok():
            interrupted()
        code = exit_code()
    except NodeExit as err:
        if str(err):
            print(f"[FATAL] {err}", file=sys.stderr)
        code = err.code
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted()
        code = exit_code()
    except Exception:  # noqa: BLE001 - see below
        # A signal can shut the context down between the ok() check and the wait set
        # that spin_once builds, which then raises RCLError: still a clean stop.
        if rclpy.ok():
            raise
        interrupted()
        code = exit_code()
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return code
