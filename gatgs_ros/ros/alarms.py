"""Alarms: callbacks due at given times, on one reusable rclpy timer (the agent's timeouts)."""

from __future__ import annotations

import heapq
import time

from rclpy.node import Node


class Alarms:
    """Callbacks due at given times, driven by one reusable timer of the node.

    Creating and destroying an rclpy timer for every wait costs about a millisecond
    each, a large share of a step when 25 robots share a process.  This timer runs
    only while something is due and ticks every ``tick_s``, so a callback fires
    between its time and one tick later.
    """

    def __init__(self, node: Node, tick_s: float, group):
        self._heap: list = []
        self._seq = 0
        self._timer = node.create_timer(tick_s, self._tick, callback_group=group,
                                        autostart=False)
        self._running = False

    def at(self, when: float, callback) -> list:
        """Call ``callback()`` at monotonic time ``when``; returns a handle for :meth:`drop`."""
        entry = [when, self._seq, callback]
        self._seq += 1
        heapq.heappush(self._heap, entry)
        if not self._running:
            self._timer.reset()
            self._running = True
        return entry

    @staticmethod
    def drop(entry: list) -> None:
        """Forget a pending callback."""
        entry[2] = None

    def _tick(self) -> None:
        now = time.monotonic()
        while self._heap and (self._heap[0][0] <= now or self._heap[0][2] is None):
            _, _, callback = heapq.heappop(self._heap)
            if callback is not None:
                callback()
        if not self._heap:
            self._timer.cancel()
            self._running = False
