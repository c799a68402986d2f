"""Run rclpy nodes on one persistent executor and shut down cleanly on SIGINT/SIGTERM.

A persistent executor per process matters: ``spin_until_future_complete`` builds a
throwaway executor per call and makes every service round trip an order of
magnitude slower.  rclpy turns SIGINT and SIGTERM into a context shutdown, which
ends ``spin`` with :class:`ExternalShutdownException`; both count as a clean stop.

**Executors** (the nodes' ``executor`` parameter): ``single_threaded`` is rclpy's
classic executor, which rebuilds its wait set on every spin; ``events`` is
``rclpy.experimental.EventsExecutor`` (a C++ event queue fed by the middleware's
callbacks).  rclpy 7.1.6's EventsExecutor runs neither coroutine subscription nor
coroutine service callbacks (it calls them and drops the coroutine), so a node
that awaits in a callback registers a plain callback that starts a task
(:func:`as_task`), and a service whose answer waits uses
:func:`create_deferred_service`.  Both work the same on either executor.  It also
resumes a task waiting on a future only after its next entity callback, so code that
resolves a future inside a task must nudge it (the agent's ``ProcessShared.nudge``: a
one-shot timer).
"""

from __future__ import annotations

import contextlib
import signal
import sys

import rclpy
from rclpy import signals as rclpy_signals
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.task import Future

RCLError = rclpy_implementation.RCLError  # as rclpy's own modules name it

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXECUTORS = ("single_threaded", "events")
SPIN_SLICE_S = 0.1  # how often the spin loop checks ``stop_requested``


def make_executor(kind: str, context=None):
    """Return a new executor of ``kind`` (one of :data:`EXECUTORS`) on ``context``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 (only when chosen)

        return EventsExecutor(context=context)
    if kind == "single_threaded":
        return SingleThreadedExecutor(context=context)
    raise NodeExit(EXIT_BAD_INPUT, f"executor must be one of {', '.join(EXECUTORS)}, "
                   f"got {kind!r}")


def as_task(node, coroutine_function):
    """Return a callback running ``coroutine_function(*args)`` as a task of ``node``'s executor."""
    def callback(*args):
        node.executor.create_task(coroutine_function, *args)
    return callback


class _Deferred:
    """A service callback's answer that a task will give (:func:`create_deferred_service`)."""

    __slots__ = ("task",)

    def __init__(self, task):
        self.task = task


def create_deferred_service(node, srv_type, name: str, handler, **kwargs):
    """Create a service whose ``async handler(request, response)`` may await its answer.

    The service callback starts the handler as a task and returns at once; the
    response goes out when the task is done (its exception, if any, is the
    executor's to report, and no response is sent).  Both executors send a
    callback's return value through the service's ``send_response``, which is
    wrapped here for that.
    """
    def callback(request, response):
        return _Deferred(node.executor.create_task(handler, request, response))

    service = node.create_service(srv_type, name, callback, **kwargs)
    send_now = service.send_response

    def send_response(response, header):
        if not isinstance(response, _Deferred):
            send_now(response, header)
            return

        def done(task: Future):
            if task.exception() is None and task.result() is not None:
                send_now(task.result(), header)
        response.task.add_done_callback(done)

    service.send_response = send_response
    return service


class NodeExit(Exception):
    """Raised by a node to end the process with ``code`` after logging ``message``."""

    def __init__(self, code: int, message: str = ""):
        super().__init__(message)
        self.code = code


class SignalLatch:
    """Remember a SIGINT or SIGTERM that comes while the nodes are being made.

    rclpy's own handlers shut the context down, but they are not there before
    ``rclpy.init`` has run, and rclpy chains to the Python handler it finds.  A
    handler that raised ``KeyboardInterrupt`` (the Python default) would raise at
    any bytecode: inside a half-made publisher, or in a ``__del__`` that swallows
    it (the process then ran on as if no signal came: a hang), and a node left
    half-made or unreferenced crashed the process at exit.  This one only sets
    :attr:`received`; the spin loop checks it, so a signal before or during the
    construction stops the process as soon as the nodes are made, and one after
    it stops the spin, as rclpy's handler does, with no exception anywhere.
    """

    def __init__(self):
        self.received = None

    def _note(self, signum, frame):
        self.received = signal.Signals(signum).name

    @contextlib.contextmanager
    def installed(self):
        """Catch the signals with :meth:`_note`; rclpy's handlers go on top after."""
        options = rclpy_signals.get_current_signal_handlers_options()
        rclpy_signals.uninstall_signal_handlers()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._note)
        try:
            yield self
        finally:
            # rclpy's handlers chain to ``_note``: a later signal shuts the context
            # down and is noted too (never SIGTERM's default, which killed with -15).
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
    executor = None
    nodes = []
    code = EXIT_OK

    def exit_code():
        return max((getattr(n, "exit_code", EXIT_OK) for n in nodes), default=EXIT_OK)

    def interrupted():
        for node in nodes:
            if hasattr(node, "on_interrupt"):
                node.on_interrupt()

    latch = SignalLatch()
    try:
        with latch.installed():
            made = factory()
            nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        kind = getattr(nodes[0], "executor_kind", "single_threaded") if nodes \
            else "single_threaded"
        executor = make_executor(kind)
        for node in nodes:
            executor.add_node(node)
        never = Future()  # spin_until_future_complete(never, t) spins for t
        while rclpy.ok() and latch.received is None and \
                not any(getattr(n, "stop_requested", False) for n in nodes):
            if kind == "events":  # its spin_once stops after one callback
                executor.spin_until_future_complete(never, timeout_sec=SPIN_SLICE_S)
            else:
                executor.spin_once(timeout_sec=SPIN_SLICE_S)
        if not rclpy.ok() or latch.received is not None:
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
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    return code
