"""Negotiated PIBT over ROS: one robot's side of :mod:`gatgs_ros.core.negotiation`.

Under grid_sim's ``arbitration:=negotiated`` no node plans for the fleet: each
agent, once it has its preference order, negotiates its move with the robots
near it and sends grid_sim the move it won (grid_sim only applies and checks).
The planning is :class:`gatgs_ros.core.negotiation.Negotiator`'s, the very code
the in-process negotiation runs; this module carries its messages
(``gatgs_msgs/Negotiation`` on ``/negotiation``) and keeps the protocol's order:

* **hello**: a robot tells the robots its sensor sees within two moves where it is,
  where it goes and its priority, and overhears the hellos of the step until it
  has every hello of its cluster (at most ``timeout_s``: a robot that says nothing
  is not heard).
* **one sequence per cluster**: turns, requests, replies, reservations and pulls
  carry the cluster and a sequence number; only the robot holding the turn (or
  asked) sends, each message takes the next number, and every robot of the
  cluster applies them in number order.  DDS keeps order per writer only; the
  numbers make a reservation reach every neighbour before anything that comes
  after it, which is what the in-process negotiation's direct calls give.
* **view**: each robot tells its neighbours a digest of the cluster it made of the
  hellos.  Robots agree on it when every hello arrives in time; a hello that comes
  too late for some of them (a slow or stopped robot) splits their views, and two
  sequences could then give one free cell to two robots.  So a move stands only
  once every neighbour in the robot's view has sent the same digest, and a robot
  that hears another one stays.  The late robot itself heard the others: it sees
  their digests differ from its own and stays too.
* **left, probe** (after planning, in any order): a move into an occupied cell
  stands once its occupant says it left, a rotation once its probe comes back.
  A robot that waits longer than ``timeout_s`` for a reply counts the other as
  unable to move; one whose move does not stand in time stays and tells no one
  it left.

One :class:`NegotiationWire` per process publishes and listens (reliable,
transient-local, so a process that matches late still gets what was sent) and
hands every message to the process's robots; with a fleet key every message is
signed and checked.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import replace
from typing import Dict, List, Mapping, Optional, Sequence, Set, Tuple

from gatgs_msgs.msg import Negotiation
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from gatgs_ros.core.grid import STAY, Cell, GridMap
from gatgs_ros.core.negotiation import Hello, Link, Negotiator, within_two_moves

from . import protocol
from .protocol import HELLO, LEFT, PROBE, PULL, REPLY, REQUEST, RESERVE, TURN, VIEW

# Messages the wire keeps for a reader that matches late, and steps a robot keeps
# messages of before it gets there.
HISTORY, KEEP_AHEAD = 4096, 2
SEQUENCED = (TURN, REQUEST, REPLY, RESERVE, PULL)


def view_digest(hellos) -> int:
    """Return a 63-bit digest of a cluster: its robots' hellos (cell, goal, priority, heard)."""
    text = repr(sorted((h.robot, h.cell, h.goal, h.waiting, h.base, h.heard) for h in hellos))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def wire_qos() -> QoSProfile:
    """Reliable and transient-local: a reader that matches late gets what it missed."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class NegotiationWire:
    """The process's publisher and subscription of ``/negotiation``."""

    def __init__(self, node, group, key, reject, nudge):
        self.key, self.reject, self.nudge = key, reject, nudge
        self.peers: Dict[int, "NegotiationPeer"] = {}
        self.num_robots: Optional[int] = None
        self.map_shape: Optional[Tuple[int, int]] = None
        self.pub = node.create_publisher(Negotiation, protocol.NEGOTIATION_TOPIC, wire_qos(),
                                         event_callbacks=protocol.lean_pub())
        node.create_subscription(Negotiation, protocol.NEGOTIATION_TOPIC, self._on_message,
                                 wire_qos(), callback_group=group,
                                 event_callbacks=protocol.lean_sub())

    def send(self, msg: Negotiation) -> None:
        """Sign (with a fleet key) and publish."""
        protocol.sign_message(msg, "negotiation", self.key)
        self.pub.publish(msg)

    def _on_message(self, msg: Negotiation) -> None:
        if not self.peers or self.num_robots is None:
            return
        problem = None if self.key is None else self.key.check("negotiation", msg,
                                                               msg.signature)
        if problem is None:
            problem = protocol.check_negotiation(msg, self.num_robots, self.map_shape)
        if problem is not None:
            self.reject(problem, f"negotiation message from robot {msg.sender}")
            return
        for peer in self.peers.values():
            peer.receive(msg)


class _StepLink(Link):
    """The link of one step's negotiator: once the robot is in another step it is cut.

    A task of a past step (a robot that was stopped and resumes) then sends nothing
    and hears no answer, so it cannot disturb the step the robot is in now.
    """

    def __init__(self, peer: "NegotiationPeer", step: int):
        self.peer, self.step = peer, step

    def current(self) -> bool:
        """Whether the robot is still in this link's step."""
        return self.peer.step == self.step

    def announce(self, sender: int, receivers: Sequence[int], cell: Cell) -> None:
        """Broadcast a reservation to the neighbours."""
        if receivers and self.current():
            self.peer._send(RESERVE, receivers, cell=cell)

    async def ask(self, sender: int, receiver: int, sender_cell: Cell) -> Optional[bool]:
        """Request a neighbour to move; its answer, ``None`` after ``timeout_s``."""
        return await self._exchange(REQUEST, receiver, sender_cell)

    async def pull(self, sender: int, receiver: int, cell: Cell) -> Optional[bool]:
        """Ask the swap partner to follow; whether it did, ``None`` after ``timeout_s``."""
        return await self._exchange(PULL, receiver, cell)

    def awaits_answer(self, robot: int) -> bool:
        """Whether ``robot`` waits on a request or pull, as the cluster's sequence says."""
        return robot in self.peer.asking

    async def _exchange(self, kind: int, receiver: int, cell: Cell) -> Optional[bool]:
        if not self.current():
            return None
        answer = await self.peer._exchange(kind, receiver, cell)
        return answer if self.current() else None


class NegotiationPeer:
    """One robot's negotiation, step by step (module doc)."""

    def __init__(self, robot: int, episode: str, gmap: GridMap, distances,
                 wire: NegotiationWire, alarms, executor, timeout_s: float):
        self.robot, self.gmap, self.ways = robot, gmap, gmap.adjacency()
        self.distances, self.wire, self.alarms = distances, wire, alarms
        self.executor, self.timeout_s = executor, timeout_s
        self.negotiator: Optional[Negotiator] = None
        self.episode = episode
        self.step = -1
        self.waiting, self.base, self.goal = 0, 0, None
        self.ahead: Dict[int, List[Negotiation]] = {}
        wire.peers[robot] = self

    # -- priorities ---------------------------------------------------------------

    def _priority(self, cell: Cell, goal: Cell) -> None:
        """Update steps waited and tie-break as :class:`gatgs_ros.core.pibt.Priorities` does."""
        if goal != self.goal:  # the first step, or a lifelong episode's next task
            self.goal, self.waiting = goal, 0
            self.base = max(0, self.distances.distance(cell, goal))
        self.waiting = 0 if cell == goal else self.waiting + 1

    # -- the step ---------------------------------------------------------------

    def _reset(self, step: int) -> None:
        self.step, self.active = step, False
        self.said: Dict[int, Tuple[Hello, Tuple[int, ...]]] = {}  # hello, its receivers
        self.missing: Optional[Set[int]] = None  # the cluster's robots not heard yet
        self.view: Optional[int] = None  # the digest of its cluster
        self.asking: Set[int] = set()  # the cluster's robots waiting for an answer
        self.views: Dict[int, int] = {}  # the neighbours' digests
        self.known: Dict[int, Hello] = {}
        self.cluster: Optional[int] = None
        self.order: List[int] = []
        self.next_seq = 0
        self.sequenced: Dict[int, Negotiation] = {}
        self.early: List[Negotiation] = []
        self.final = self.confirmed = self.cycle = self.probe_sent = False
        self.gave_up = False
        self.in_view: List[int] = []
        self.left_from: Set[int] = set()
        self.left_sent: Set[int] = set()
        self.held_probes: List[int] = []
        self._reply: Optional[Future] = None
        self._wake: Optional[Future] = None

    async def negotiate(self, step: int, cell: Cell, goal: Cell,
                        seen: Mapping[Cell, int], parked: Sequence[Cell], order: Sequence[int],
                        swap: bool, hindrance: bool, within_s: float) -> Tuple[int, bool]:
        """Return this robot's move for ``step`` and whether it was negotiated in full.

        ``seen`` is what its sensor reports (cell -> robot), ``parked`` the sense's
        parked dead ends.  A robot whose move does not stand within ``within_s``
        seconds gives up: ``False``, it stays, and it tells no one it left.
        """
        give_up = time.monotonic() + within_s
        self.negotiator = Negotiator(self.robot, self.gmap, self.distances.field, swap,
                                     hindrance)  # one a step: a past step's tasks keep theirs
        self._priority(cell, goal)
        self._reset(step)
        near = tuple(within_two_moves(self.ways, cell, seen))
        self.said[self.robot] = (Hello(self.robot, cell, goal, self.waiting, self.base), near)
        if near:
            self._send(HELLO, near, cell=cell)
        for msg in self.ahead.pop(step, []):
            self.receive(msg)
        self.ahead = {s: m for s, m in self.ahead.items() if s > step}
        await self._until(self._cluster_heard)  # who said nothing by then is not heard
        if step != self.step:
            return STAY, False  # superseded: the robot is in a later step
        self.known = self._cluster()
        self.view = view_digest(self.known.values())
        self.in_view = [r for r in near if r in self.known]  # whose view must agree
        if near:
            self._send(VIEW, near)
        me = self.known[self.robot]
        self.order = [h.robot for h in sorted(self.known.values(), key=lambda h: h.rank)]
        self.cluster = self.order[0]
        sensed = {c: r for c, r in seen.items() if r in near}
        self.negotiator.begin(me, order, self.known, sensed, frozenset(parked),
                              _StepLink(self, step))
        self.active = True
        early, self.early = self.early, []
        for msg in early:
            self._sequence(msg)
        if self.cluster == self.robot:
            self._spawn(self._hold_turn, step, self.negotiator)
        if not await self._until(self._done, give_up) or step != self.step \
                or self._disagree():
            self.gave_up = True
            return STAY, False
        return self.negotiator.action, True

    async def _until(self, condition, give_up: Optional[float] = None) -> bool:
        """Wait (``timeout_s`` or until ``give_up``) until ``condition()``; whether it held."""
        give_up = time.monotonic() + self.timeout_s if give_up is None else give_up
        while not condition():
            if time.monotonic() >= give_up:
                return False
            self._wake = Future()
            alarm = self.alarms.at(give_up, lambda fut=self._wake: self._settle(fut, None))
            await self._wake
            self.alarms.drop(alarm)
        return True

    def _poke(self) -> None:
        if self._wake is not None:
            self._settle(self._wake, None)

    def _spawn(self, coroutine, *args) -> None:
        """Start a task of this robot, and get it going (as :meth:`_settle`)."""
        self.executor.create_task(coroutine, *args)
        self.wire.nudge()

    def _settle(self, fut: Future, value) -> None:
        """Resolve a future this robot's task awaits, and get the task going."""
        if not fut.done():
            fut.set_result(value)
            self.wire.nudge()

    def _cluster_ids(self) -> Set[int]:
        """Return this robot's cluster from the hellos heard: robots linked by chains of them."""
        cluster, frontier = {self.robot}, [self.robot]
        while frontier:
            frontier = [r for at in frontier for r in self.said[at][1]
                        if r in self.said and r not in cluster]
            cluster.update(frontier)
        return cluster

    def _cluster(self) -> Dict[int, Hello]:
        """Return the hellos of this robot's cluster, each with the neighbours that heard it."""
        return {r: replace(self.said[r][0], heard=tuple(q for q in self.said[r][1]
                                                        if q in self.said))
                for r in self._cluster_ids()}

    def _cluster_heard(self) -> bool:
        """Whether every robot a hello of this robot's cluster went to said hello too."""
        self.missing = {q for r in self._cluster_ids() for q in self.said[r][1]
                        if q not in self.said}
        return not self.missing

    def _done(self) -> bool:
        """Whether its move stands, or it must stay (passing the turn goes on meanwhile)."""
        return self._disagree() or self.final and (not self.negotiator.moves()
                                                   or self._stands())

    def _stands(self) -> bool:
        """Whether its move stands: confirmed, and every neighbour of its view agrees on it."""
        return self.confirmed and all(self.views.get(r) == self.view for r in self.in_view)

    def _disagree(self) -> bool:
        """Whether a neighbour of its view negotiates in another cluster: then it stays."""
        return any(self.views.get(r, self.view) != self.view for r in self.in_view)

    # -- sending ------------------------------------------------------------------

    def _send(self, kind: int, receivers: Sequence[int], *, cell: Cell = (0, 0),
              ok: bool = False, origin: int = 0) -> None:
        msg = Negotiation(episode_id=self.episode, step=self.step, sender=self.robot,
                          kind=kind, receivers=[int(r) for r in receivers], row=int(cell[0]),
                          col=int(cell[1]), ok=bool(ok), origin=int(origin))
        if kind == HELLO:
            msg.goal_row, msg.goal_col = int(self.goal[0]), int(self.goal[1])
            msg.waiting, msg.base = int(self.waiting), int(self.base)
        if kind == VIEW:
            msg.view = self.view
        if kind in SEQUENCED:
            if self.cluster is None:
                return  # not in a cluster (yet): it has no place in any sequence
            msg.cluster, msg.seq = self.cluster, self.next_seq
            self.next_seq += 1
            self._follow(msg)  # as the others apply it
        self.wire.send(msg)

    async def _exchange(self, kind: int, receiver: int, cell: Cell) -> Optional[bool]:
        self._reply = fut = Future()
        self._send(kind, [receiver], cell=cell)
        alarm = self.alarms.at(time.monotonic() + self.timeout_s,
                               lambda: self._settle(fut, None))
        answer = await fut
        self.alarms.drop(alarm)
        self._reply = None
        return answer

    # -- receiving ----------------------------------------------------------------

    def receive(self, msg: Negotiation) -> None:
        """Take one message off the wire (the wire hands every robot every message)."""
        if msg.episode_id != self.episode or msg.sender == self.robot or msg.step < self.step:
            return
        if msg.step > self.step:
            if msg.step <= self.step + KEEP_AHEAD:
                self.ahead.setdefault(int(msg.step), []).append(msg)
            return
        mine = self.robot in msg.receivers
        if msg.kind == HELLO:  # overheard, whoever it is for: it may be of the cluster
            sender = int(msg.sender)
            self.said[sender] = (Hello(sender, (int(msg.row), int(msg.col)),
                                       (int(msg.goal_row), int(msg.goal_col)),
                                       int(msg.waiting), int(msg.base)),
                                 tuple(int(r) for r in msg.receivers))
            if self.missing is None or sender in self.missing:
                self._poke()  # only a robot the cluster waits for can change it
        elif msg.kind == VIEW and mine:
            self.views[int(msg.sender)] = int(msg.view)
            self._confirm()
        elif msg.kind == LEFT and mine:
            self.left_from.add(int(msg.sender))
            self._confirm()
        elif msg.kind == PROBE and mine:
            self.held_probes.append(int(msg.origin))
            self._confirm()
        elif msg.kind in SEQUENCED:
            if self.active:
                if msg.kind == RESERVE and msg.cluster == self.cluster:
                    self._reservation(msg)  # at once too: a robot that answered late
                self._sequence(msg)         # numbers its messages as another already did
            elif self.cluster is None:
                self.early.append(msg)

    def _sequence(self, msg: Negotiation) -> None:
        """Apply the cluster's messages in number order (the others wait for their turn)."""
        if msg.cluster != self.cluster or msg.seq < self.next_seq:
            return
        self.sequenced[int(msg.seq)] = msg
        while self.next_seq in self.sequenced:
            self._apply(self.sequenced.pop(self.next_seq))

    def _follow(self, msg: Negotiation) -> None:
        """Keep track of who waits for an answer: an asker from its request to the reply."""
        if msg.kind in (REQUEST, PULL):
            self.asking.add(int(msg.sender))
        elif msg.kind == REPLY:
            self.asking.difference_update(int(r) for r in msg.receivers)

    def _apply(self, msg: Negotiation) -> None:
        self.next_seq += 1
        self._follow(msg)
        mine = list(msg.receivers) == [self.robot]
        sender, cell = int(msg.sender), (int(msg.row), int(msg.col))
        if msg.kind == RESERVE:
            self._reservation(msg)
        elif msg.kind == REPLY and mine and self._reply is not None:
            self._settle(self._reply, bool(msg.ok))
        elif msg.kind == REQUEST and mine:
            self._spawn(self._answer, self.step, self.negotiator, int(msg.seq), sender, cell)
        elif msg.kind == PULL and mine:
            followed = self.negotiator.on_pull(sender, cell)
            self._send(REPLY, [sender], ok=followed)
            self.final = self.final or followed
            self._confirm()
        elif msg.kind == TURN and mine:
            self._spawn(self._hold_turn, self.step, self.negotiator, int(msg.seq))

    def _reservation(self, msg: Negotiation) -> None:
        """Take a reservation (idempotent: it may come once at once and once in order)."""
        sender = int(msg.sender)
        if self.robot in msg.receivers:
            self.negotiator.on_reserve(sender, (int(msg.row), int(msg.col)))
            self._confirm()
        else:  # overheard: the sender is planned (whom the turn skips)
            self.negotiator.planned.add(sender)

    def _moved_on(self, seq: int) -> bool:
        """Whether the cluster's sequence went on past ``seq`` without this robot.

        The one it came from gave up waiting (this robot was stopped or slow): acting
        now would number messages another robot has numbered already.
        """
        return self.next_seq != seq + 1

    async def _answer(self, step: int, negotiator: Negotiator, seq: int, asker: int,
                      asker_cell: Cell) -> None:
        if self._moved_on(seq):
            return  # its asker counted it as unable to move: it stays, unplanned
        moved = await negotiator.on_request(asker, asker_cell)
        if step != self.step:
            return
        self.final = True
        self._send(REPLY, [asker], ok=moved)
        self._confirm()

    async def _hold_turn(self, step: int, negotiator: Negotiator,
                         seq: Optional[int] = None) -> None:
        if seq is not None and self._moved_on(seq):
            return
        if not negotiator.is_planned():
            await negotiator.plan()
            if step != self.step:
                return
            self.final = True
        at = self.order.index(self.robot)
        following = [r for r in self.order[at + 1:] if r not in negotiator.planned]
        if following:
            self._send(TURN, [following[0]])
        self._confirm()

    # -- after planning: left and probe -----------------------------------------

    def _confirm(self) -> None:
        """Send what this robot's standing move owes (module doc); wake the step."""
        if self.gave_up or self._disagree():
            self._poke()  # it stays: it owes nobody anything
            return
        if self.final and self.negotiator.moves():
            neg = self.negotiator
            occupant = neg.leaves_for()
            if neg.closes and not self.probe_sent and occupant is not None:
                self.probe_sent = True
                self._send(PROBE, [occupant], origin=self.robot)
            probes, self.held_probes = self.held_probes, []
            for origin in probes:
                if origin == self.robot:
                    self.cycle = True
                elif occupant is not None:
                    self._send(PROBE, [occupant], origin=origin)
            self.confirmed = self.confirmed or occupant is None or self.cycle \
                or occupant in self.left_from
            follower = neg.follower()
            if self._stands() and follower is not None and follower not in self.left_sent:
                self.left_sent.add(follower)
                self._send(LEFT, [follower])
        elif self.final:
            self.held_probes = []  # it stays: the probe ends here
        self._poke()
