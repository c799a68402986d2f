"""A service call that only an acceptable reply completes: the one rclpy workaround.

rclpy completes a call's future with the first answer of any server of the name;
a second node posing as a robot could answer first.  :func:`vetted_call` swaps
the future rclpy keeps in the client's private ``_pending_requests`` for one that
ignores refused answers.  It is the only place that touches rclpy's private API;
``test/test_vetted_call.py`` fails loudly if that API changes.
"""

from __future__ import annotations

from typing import Callable

from rclpy.task import Future


class VettedFuture(Future):
    """A service call's future that only a reply passing ``accept(reply)`` completes.

    A service name can have several servers (a second node posing as the robot);
    each answers a request and rclpy completes the future with the first answer,
    dropping the rest.  This future ignores answers ``accept`` refuses, so the
    genuine server's answer still counts when an impostor's came first.
    """

    def __init__(self, accept: Callable[[object], bool]):
        super().__init__()
        self._accept = accept

    def set_result(self, result) -> None:
        """Complete with ``result`` if it is acceptable, else keep waiting."""
        if result is None or self._accept(result):
            super().set_result(result)


def vetted_call(client, request, accept: Callable[[object], bool]) -> Future:
    """Send ``request`` and return a :class:`VettedFuture` of its first acceptable reply.

    rclpy keeps a call's future in the client's private ``_pending_requests``; it
    is swapped for the vetted one right after sending (nothing can answer in
    between: this runs on the executor's thread).  Without that attribute the
    plain future is returned and a refused reply simply fails the request.
    """
    fut = client.call_async(request)
    pending = getattr(client, "_pending_requests", None)
    lock = getattr(client, "_lock", None)
    if not isinstance(pending, dict) or lock is None:
        return fut
    vetted = VettedFuture(accept)
    with lock:
        for seq, known in pending.items():
            if known is fut:
                pending[seq] = vetted
                break
        else:
            return fut
    vetted.add_done_callback(client.remove_pending_request)
    return vetted
