"""What the robots of one agent process share: feature clients, batches, timers, status."""

from __future__ import annotations

import resource
import time
from typing import TYPE_CHECKING, Dict, List, Optional

from gatgs_msgs.msg import EpisodeStatus
from gatgs_msgs.srv import GetFeatures
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from gatgs_ros.policy.variants import GRAPH_FILTER

from . import protocol
from .alarms import Alarms
from .embedding_inbox import EmbeddingInbox
from .negotiation_peer import NegotiationPeer, NegotiationWire

if TYPE_CHECKING:  # pragma: no cover
    from .agent_node import RobotAgent

NUDGE_S = 1e-6  # the one-shot timer of ProcessShared.nudge: due at once
# Statuses the process's subscription keeps until it takes them.  Every grid_sim's
# status is latched, so a process that starts while two grid_sims share the domain
# gets both latched statuses at once; with one slot the second could drop the first,
# its own episode's, and the robots would never bind.
KEEP_STATUSES = 8
# The longest a think batch waits for the senses of the process's other robots (the
# same step's senses come as one burst; a lost one must not hold the others up long).
GATHER_S = 0.005


def footprint() -> str:
    """Return this process's CPU time so far and its peak resident memory, for the log."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return (f"{usage.ru_utime + usage.ru_stime:.2f} s CPU, peak RSS "
            f"{usage.ru_maxrss / 1024:.0f} MiB")  # Linux: ru_maxrss in KiB


class ProcessShared:
    """What the robots of one process share: feature clients, timers, the episode status.

    rclpy's wait set grows with every client and timer of every node in the
    process, and each is rebuilt on every spin.  A client to robot ``j`` serves
    every local robot (a request names its requester), so one per peer and
    process is enough; the two alarm timers likewise.  ``/episode_status`` (one
    message a step, the same for every robot) is taken once per process and
    handed to each robot, instead of once per robot.  They live on the first
    robot's node.
    """

    def __init__(self):
        self.owner: Optional[Node] = None
        self.group = ReentrantCallbackGroup()
        self.peers: Dict[int, object] = {}
        self.answered: set = set()  # peers whose service has answered this process
        self._connected: set = set()  # peers whose client is ready (service discovered)
        self._announcing: List["RobotAgent"] = []  # robots waiting for the clients
        self.timeouts: Optional[Alarms] = None
        self.polls: Optional[Alarms] = None
        self._nudge_timer = None
        self._gather_timer = None
        self._queued = {"think": [], "decide": []}  # (item, future) of the next batches
        self._scheduled = {"think": False, "decide": False}  # its batch task is made
        self.robots: List["RobotAgent"] = []
        self.inbox: Optional[EmbeddingInbox] = None  # embedding_transport:=topic only
        self.wire: Optional[NegotiationWire] = None  # arbitration:=negotiated only

    def adopt(self, node: "RobotAgent", timeout_s: float, retry_s: float,
              poll_s: float) -> None:
        """Take ``node`` in; the first one owns the timers and the status subscription.

        Every robot of the process is made before the executor spins, so none
        misses a status (the latched one included).
        """
        self.robots.append(node)
        if self.owner is None:
            self.owner = node
            node.create_subscription(EpisodeStatus, protocol.STATUS_TOPIC, self._on_status,
                                     protocol.latched_qos(KEEP_STATUSES),
                                     callback_group=self.group,
                                     event_callbacks=protocol.lean_sub())
            # Request retries and timeouts (resolution a tenth of the timeout, a
            # quarter of the retry interval) and discovery polls.
            self.timeouts = Alarms(node, min(timeout_s / 10.0, retry_s / 4.0), self.group)
            self.polls = Alarms(node, poll_s, self.group)
            self._nudge_timer = node.create_timer(NUDGE_S, self._nudged,
                                                  callback_group=self.group, autostart=False)
            self._gather_timer = node.create_timer(GATHER_S, self._gathered,
                                                   callback_group=self.group, autostart=False)
            if node.embedding_pub is not None:
                self.inbox = EmbeddingInbox(node, self.group, node.embedding_depth, self.nudge,
                                            node.embedding_problem, node._reject)

    def nudge(self) -> None:
        """Get the tasks that await a future just resolved going again.

        The classic executor only needs waking.  rclpy 7.1.6's EventsExecutor
        resumes a waiting task after its next entity callback (a message, a timer),
        not after another task: a future resolved in a task (a reply's done
        callback, this robot's embedding offered to a waiting request) would sit
        until the next spin slice, about 100 ms.  A one-shot timer is that callback.
        """
        if self.owner.executor_kind == "events":
            self._nudge_timer.reset()
        elif self.owner.executor is not None:
            self.owner.executor.wake()

    def _on_status(self, msg: EpisodeStatus) -> None:
        for robot in self.robots:
            robot.on_status(msg)

    def _nudged(self) -> None:
        self._nudge_timer.cancel()

    async def think(self, brain, position, neighbours, step: int):
        """Return ``brain``'s ``S_i`` and, if it asks no one, its action (else ``None``).

        One batch with the process's robots entering ``step``: it waits (at most
        :data:`GATHER_S`) until no robot of the process that was at ``step - 1`` is
        left out.  A robot that asks no one and needs no exchange round decides in
        the same batch.
        """
        return await self._batch("think", (brain, position, neighbours), step)

    async def decide(self, brain) -> int:
        """Return ``brain``'s action (messages received), batched like :meth:`think`."""
        return await self._batch("decide", brain)

    async def _batch(self, kind: str, item, step: Optional[int] = None):
        """Queue ``item`` for the next batch of ``kind``; return its result.

        The senses of one step reach a process's robots together, and most robots
        decide right after they think.  The batch runs as a task, after the
        callbacks already queued, and every robot that queues before it runs joins
        it; the engine is exact, so a batch gives each robot the bits it would get
        alone.  A think batch first gathers the robots still to enter ``step``.
        """
        fut = Future()
        self._queued[kind].append((item, fut))
        if not self._scheduled[kind]:
            if kind == "think" and self._awaited(step):
                self._gather_timer.reset()
            else:
                self._schedule(kind)
        return await fut

    def _awaited(self, step: int) -> bool:
        """Whether a robot of the process, bound and mapped, has yet to enter ``step``."""
        return any(r.brain is not None and r.step == step - 1 for r in self.robots)

    def _schedule(self, kind: str) -> None:
        if kind == "think":
            self._gather_timer.cancel()
        self._scheduled[kind] = True
        self.owner.executor.create_task(self._run_batch, kind)

    def _gathered(self) -> None:
        """Think with the robots that came: the gather wait ran out."""
        self._gather_timer.cancel()
        if self._queued["think"] and not self._scheduled["think"]:
            self._schedule("think")

    def _run_batch(self, kind: str) -> None:
        from gatgs_ros.policy.api import decide_together, think_together  # noqa: PLC0415

        batch, self._queued[kind] = self._queued[kind], []
        self._scheduled[kind] = False
        items, futures = zip(*batch)
        try:
            if kind == "decide":
                results = decide_together(items)
            else:
                brains, positions, seen = zip(*items)
                requests = think_together(brains, positions, seen)
                alone = [k for k, b in enumerate(brains) if not requests[k]
                         and b.rounds == 1 and b.variant.aggregator != GRAPH_FILTER]
                actions = {} if not alone else \
                    dict(zip(alone, decide_together([brains[k] for k in alone])))
                results = [(r, actions.get(k)) for k, r in enumerate(requests)]
        except Exception as err:  # noqa: BLE001 - each robot's task raises it, as alone
            for fut in futures:
                fut.set_exception(err)
        else:
            for fut, result in zip(futures, results):
                fut.set_result(result)
        self.nudge()  # the robots' tasks await these futures

    def announce_when_connected(self, robot: "RobotAgent", timeout_s: float) -> None:
        """Call ``robot.announce()`` once every feature client of the process is ready.

        A client made just before step 0 is often not discovered by its server yet,
        and the server's replies to it are lost until it is (seconds on a fleet of
        100): so a robot waits for its process's clients (at most ``timeout_s``, so
        that a peer that never comes cannot keep it from acting) before it announces
        itself to grid_sim.
        """
        self._announcing.append(robot)
        if len(self._announcing) == 1:
            self.owner.executor.create_task(self._connect_then_announce, timeout_s)

    async def _connect_then_announce(self, timeout_s: float) -> None:
        give_up = time.monotonic() + timeout_s
        while time.monotonic() < give_up:
            waiting = [j for j, c in self.peers.items()
                       if j not in self._connected and not c.service_is_ready()]
            self._connected.update(j for j in self.peers if j not in waiting)
            if not waiting:
                break
            await self.owner.poll_wait()
        robots, self._announcing = self._announcing, []
        robots[0].get_logger().info(f"process of robots {[r.robot_id for r in robots]} "
                                    f"connected: {footprint()}")
        for robot in robots:
            robot.announce()

    def negotiation_peer(self, robot: "RobotAgent", gmap, distances) -> NegotiationPeer:
        """Return ``robot``'s side of negotiated arbitration, on the process's one wire."""
        if self.wire is None:
            self.wire = NegotiationWire(self.owner, self.group, robot.key, self.owner._reject,
                                        self.nudge)
        self.wire.num_robots, self.wire.map_shape = robot.num_agents, gmap.grid.shape
        return NegotiationPeer(robot.robot_id, robot.episode, gmap, distances, self.wire,
                               self.timeouts, robot.executor,
                               float(robot.settings["negotiation_timeout_s"]))

    def client(self, peer: int):
        """Return the process's client of robot ``peer``'s feature service.

        Under the topic transport the process follows ``peer``'s embedding topic too.
        """
        found = self.peers.get(peer)
        if found is None:
            found = self.owner.create_client(GetFeatures, protocol.features_service(peer),
                                             callback_group=self.group)
            self.peers[peer] = found
            if self.inbox is not None:
                self.inbox.follow(peer)
        return found
