"""The embeddings a process's robots asked for, as they come in on the peers' topics.

Under ``embedding_transport:=topic`` a robot still asks over the feature service
(who asks whom is the paper's request-reply selection), but the answer only says
yes: the value itself is published once per step and round on the server's
``/robot_<j>/embedding`` topic.  One :class:`EmbeddingInbox` per agent process
holds a subscription per peer (made with the peer's feature client, so
``preconnect`` covers both) and the samples that arrived, until a robot takes the
one its request named.  The topic is transient-local: a sample published before
a new subscription matched still reaches it.  A sample is kept only if ``vet``
finds nothing wrong with it (the fleet key's signature, the bound episode: so
neither a forger nor a replay of another episode can fill a value's slots before
the real one comes) and its step is near the one the process asks for now; the
robot that takes one checks the rest (sender, step, round, width).
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

from gatgs_msgs.msg import Embedding
from rclpy.task import Future

from . import protocol

KEEP_PER_KEY = 4  # samples kept per (peer, step, round), the vetted ones only
# The steps kept around the one the process's robots ask for now: a value is asked
# for at most a step ahead of its server, and a sample outside the window (a stale
# one, or a made-up far step that would keep memory or push real ones out) is dropped.
BEHIND, AHEAD = 2, 4


class EmbeddingInbox:
    """Subscriptions to the peers' embedding topics and the samples they brought."""

    def __init__(self, node, group, depth: int, wake: Callable[[], None],
                 vet: Callable[[Embedding], Optional[str]],
                 reject: Callable[[str, str], None]):
        self._node = node
        self._group = group
        self._qos = protocol.latched_qos(depth)
        self._wake = wake
        self._vet, self._reject = vet, reject
        self._subs: Dict[int, object] = {}
        self._samples: Dict[Tuple[int, int, int], List[Embedding]] = {}
        self._waiting: List[Future] = []
        self._asking = 0  # the step the process's robots ask for now

    def follow(self, peer: int) -> None:
        """Subscribe to ``peer``'s embedding topic (once per process)."""
        if peer not in self._subs:
            self._subs[peer] = self._node.create_subscription(
                Embedding, protocol.embedding_topic(peer),
                lambda msg, j=peer: self._arrived(j, msg), self._qos,
                callback_group=self._group, event_callbacks=protocol.lean_sub())

    def asking(self, step: int) -> None:
        """Say the process's robots ask for ``step`` now: older samples go."""
        if step > self._asking:
            self._asking = step
            for old in [k for k in self._samples if k[1] < step - BEHIND]:
                del self._samples[old]

    def _arrived(self, peer: int, msg: Embedding) -> None:
        key = (peer, int(msg.step), int(msg.exchange_round))
        if not self._asking - BEHIND <= key[1] <= self._asking + AHEAD:
            return
        problem = self._vet(msg)
        if problem is not None:
            self._reject(problem, f"embedding on robot {peer}'s topic for step {key[1]} "
                         f"round {key[2]}")
            return
        kept = self._samples.setdefault(key, [])
        if len(kept) < KEEP_PER_KEY:
            kept.append(msg)
        waiting, self._waiting = self._waiting, []
        for fut in waiting:
            if not fut.done():
                fut.set_result(None)
        if waiting:
            self._wake()

    def samples(self, peer: int, step: int, round_: int) -> List[Embedding]:
        """Return what came from ``peer``'s topic for ``step`` and ``round_`` so far."""
        return list(self._samples.get((peer, step, round_), ()))

    def next_arrival(self) -> Future:
        """Return a future resolved when the next sample arrives."""
        fut = Future()
        self._waiting.append(fut)
        return fut
