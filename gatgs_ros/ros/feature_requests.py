"""How a robot asks its neighbours for their features: requests, retries, timeouts, checks.

:class:`FeatureRequests` is a part of :class:`~.agent_node.RobotAgent` (a mixin:
it uses the node's clients, alarms, fleet key and rejection counter), kept apart
because it is the one place a step's request-reply exchange is written: who is
asked, when a request is sent again, when it counts as failed or timed out, and
which replies are accepted (:mod:`.vetted_call` drops the others).
"""

from __future__ import annotations

import time
from typing import Tuple

from gatgs_msgs.srv import GetFeatures
from rclpy.task import Future

from . import protocol
from .alarms import Alarms
from .vetted_call import vetted_call


class FeatureRequests:
    """The request side of the feature exchange, for :class:`~.agent_node.RobotAgent`."""

    async def poll_wait(self) -> None:
        """Wait one discovery poll period."""
        fut = Future()
        self._polls.at(time.monotonic() + self.poll_s, lambda: self._resolve(fut, None))
        await fut

    def _reply_acceptor(self, peer: int, step: int, round_: int, width: int):
        """Return ``accept(reply)`` for the replies of ``peer`` to this step's request."""
        def accept(reply) -> bool:
            problem = self._signature_problem("reply", reply)
            if problem is None and reply.episode_id != self.episode:
                problem = "other_episode"
            if problem is None:
                problem = protocol.check_reply(reply, peer, self.robot_id, step, round_,
                                               width)
            if problem is not None:
                self._reject(problem, f"feature reply from robot {peer} for step {step} "
                             f"round {round_}")
                return False
            return True
        return accept

    async def _exchange(self, step: int, round_: int, peers,
                        width: int) -> Tuple[dict, int, int, int]:
        """Ask every peer for its round value: (replies, sent, failed, timed out).

        Each value is ``width`` floats.
        A request unanswered after ``feature_retry_s`` is sent again (a reply can be
        lost while a new client and the server are still discovering each other;
        the server counts a requester once per step and round), until
        ``feature_timeout_s``; after ``feature_first_retry_s`` while the peer has not
        answered the process yet.  A peer whose service is not discovered in time
        counts as failed and timed out; a refusal (``ok=false``) as failed only.
        A reply that fails the checks (another episode, a bad signature, not an
        answer to this request) is rejected, and the request waits on for a good one.
        ``sent`` counts requests on the wire, retries included.
        """
        now = time.monotonic()
        deadline = now + self.timeout_s
        clients = {j: self._client(j) for j in peers}
        # Asked once per peer and poll (each asks the ROS graph: ~0.3 ms on a busy host).
        ready = {j: c.service_is_ready() for j, c in clients.items()}
        while not all(ready.values()) and time.monotonic() < deadline:
            await self.poll_wait()
            ready = {j: seen or clients[j].service_is_ready() for j, seen in ready.items()}
        request = GetFeatures.Request(episode_id=self.episode, step=step,
                                      requester_id=self.robot_id, exchange_round=round_)
        protocol.sign_message(request, "request", self.key)
        inbox = self.shared.inbox  # topic transport: a yes comes back, the value on a topic
        if inbox is not None:
            inbox.asking(step)  # before any request: the value may beat the yes
        accept = {j: self._reply_acceptor(j, step, round_, width if inbox is None else 0)
                  for j in clients}
        pending = {j: [] for j, seen in ready.items() if seen}
        unsent = len(peers) - len(pending)
        replies, failed, timed_out, sent = {}, unsent, unsent, 0
        acked = []
        resend_at = {j: 0.0 for j in pending}
        while pending:
            now = time.monotonic()
            for j, futures in pending.items():
                if now >= resend_at[j] and not any(f.done() for f in futures):
                    futures.append(vetted_call(clients[j], request, accept[j]))
                    resend_at[j] = now + (self.retry_s if j in self.shared.answered
                                          else self.first_retry_s)
                    sent += 1
            wake = Future()
            for futures in pending.values():
                for f in futures:
                    f.add_done_callback(lambda _f: self._resolve(wake, None))
            alarm = self._timeouts.at(min([deadline, *(resend_at[j] for j in pending)]),
                                      lambda: self._resolve(wake, None))
            if not any(f.done() for fs in pending.values() for f in fs):
                await wake
            Alarms.drop(alarm)
            expired = time.monotonic() >= deadline
            for j in list(pending):
                done = [f for f in pending[j] if f.done()]
                if not done and not expired:
                    continue
                for f in pending.pop(j):
                    if f not in done[:1]:
                        clients[j].remove_pending_request(f)
                reply = done[0].result() if done else None
                if reply is None:
                    failed += 1
                    timed_out += 1
                    continue
                self.shared.answered.add(j)
                if reply.ok and reply.step == step:
                    if inbox is None:
                        replies[j] = list(reply.features)
                    else:
                        acked.append(j)
                else:
                    failed += 1
        if acked:
            replies.update(await self._take_embeddings(acked, step, round_, width, deadline))
            missed = len(acked) - sum(1 for j in acked if j in replies)
            failed, timed_out = failed + missed, timed_out + missed
        return replies, sent, failed, timed_out

    async def _take_embeddings(self, peers, step: int, round_: int, width: int,
                               deadline: float) -> dict:
        """Take each peer's value of this step and round from its topic, until ``deadline``.

        A sample that fails the checks (signature, episode: checked again, the
        episode may have been bound since it came; not this value) is rejected
        once and the robot waits on for a good one; a peer whose value
        has not come by the deadline is left out (counted failed and timed out).
        """
        inbox, got, judged = self.shared.inbox, {}, set()
        while True:
            for j in peers:
                if j in got:
                    continue
                for msg in inbox.samples(j, step, round_):
                    if id(msg) in judged:
                        continue
                    judged.add(id(msg))
                    problem = self.embedding_problem(msg) or \
                        protocol.check_embedding(msg, j, step, round_, width)
                    if problem is None:
                        got[j] = list(msg.features)
                        break
                    self._reject(problem, f"embedding from robot {j}'s topic for step "
                                 f"{step} round {round_}")
            if len(got) == len(peers) or time.monotonic() >= deadline:
                return got
            wake = inbox.next_arrival()
            alarm = self._timeouts.at(deadline, lambda: self._resolve(wake, None))
            await wake
            Alarms.drop(alarm)
