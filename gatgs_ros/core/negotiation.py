"""PIBT negotiated by the robots themselves: no central arbiter, the same moves.

Central PIBT (:func:`gatgs_ros.core.pibt.pibt_step`) hears every robot's order
and plans everyone.  Here each robot is a :class:`Negotiator` that knows only its
own order and what the robots within two moves tell it, and PIBT becomes a
protocol between them:

* **hello** (start of a step): a robot tells the robots within two moves (its
  *neighbours*: every robot that can want a cell next to it) its cell, goal and
  priority (steps waited, start distance, id).  The robots linked by chains of
  neighbours that said hello are a *cluster*; every robot of it overhears the
  cluster's hellos, so each knows the cluster's robots, cells and priorities.  A
  robot that does not say hello is not heard of: it counts as a wall.
* **turn**: the cluster's highest-priority robot plans first; whoever ends a
  session hands the turn to the next robot in priority order that is not planned
  yet.  Robots of other clusters cannot touch the same cells or robots, so clusters
  negotiate at once, and sessions in priority order within a cluster give exactly
  central PIBT's result.
* **request / reply** (priority inheritance): a robot that wants the cell of an
  unplanned neighbour reserves it and asks it to move; the occupant plans with the
  asker's cell barred and replies whether it moved; on "cannot" (or no reply) the
  asker backtracks to its next choice.
* **reserve**: every cell a robot reserves (and that it is planned) goes to its
  neighbours, the only robots that could want that cell.
* **pull** (PIBT's swap): a robot that backs off asks its swap partner to follow
  into its cell; the partner does if its own order has that move.
* **left, probe**: a move into a cell another robot stood on stands once that robot
  says it *left* (it says so once its own move stands); a rotation stands once the
  *probe* of the robot that closed it comes back round.  Only a robot that takes the
  cell of one still waiting for an answer can close a rotation (every rotation has
  one), so only such a robot sends a probe.
* **view** (over ROS, :mod:`gatgs_ros.ros.negotiation_peer`): a digest of the cluster
  each robot made of the hellos, so robots whose views a late hello split stay.

Hellos, requests, replies, reservations and pulls are addressed to neighbours, the
turn to the robot it passes to; every robot of a cluster also *overhears* its
cluster's hellos and sequence (one shared channel, as a DDS topic is, or a radio
whose range covers the cluster), which is how each learns its cluster, who is
planned and, over ROS, applies the messages in one order.  So a robot *sends* a
small bounded number of messages a step (one hello, one turn, a request and a
reservation per choice it tries, one reply, pull, left ...), and *hears* its
cluster's.

A robot moves only into a cell it reserved, and only its neighbours could reserve
that cell, before or after it in its cluster's single sequence of sessions: so no
two robots ever take the same cell, whoever is silent.  A neighbour that does not
answer counts as unable to move (the asker keeps the cell it asked for reserved, so
nobody enters it), and one that dies after it answered leaves its cell occupied,
which only a "left" would have opened.  The dead ends where a robot is parked on
its goal (the swap walks' walls, which can lie beyond anyone's neighbours) are
given to the robots as a map update (grid_sim's sense), not negotiated.

Exact equality with central PIBT needs each cluster's sessions in priority order,
and a robot cannot know from its neighbours alone that no higher robot's push is
coming through its lower-priority neighbours: that is why the cluster overhears
its hellos and the turn goes round it in priority order (:class:`Tally` counts the
messages; docs/negotiation.md measures them).

Written by hand: no package runs PIBT as a message protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, FrozenSet, List, Mapping, Optional, Sequence, Set, Tuple

import numpy as np

from .grid import DELTAS, STAY, Cell, GridMap, action_between
from .pibt import (field_distance, first_cell, parked_dead_ends, rank_by_hindrance,
                   swap_possible, swap_required)

KINDS = ("hello", "turn", "request", "reply", "reserve", "pull", "probe", "left", "view")


@dataclass(frozen=True)
class Hello:
    """What a robot tells its cluster at the start of a step."""

    robot: int
    cell: Cell
    goal: Cell
    waiting: int  # steps since it last stood at its goal
    base: int  # its start's (or task's) distance to the goal: the tie-break
    heard: Tuple[int, ...] = ()  # the neighbours whose hello it heard, ids ascending

    @property
    def rank(self) -> Tuple[int, int, int]:
        """Sort key, highest priority first (as :class:`gatgs_ros.core.pibt.Priorities`)."""
        return (-self.waiting, -self.base, self.robot)


class Link:
    """How negotiators reach each other; ``None`` from :meth:`ask` means no answer in time."""

    def announce(self, sender: int, receivers: Sequence[int], cell: Cell) -> None:
        """Tell ``receivers`` that ``sender`` reserved ``cell`` (and so is planned)."""
        raise NotImplementedError

    async def ask(self, sender: int, receiver: int, sender_cell: Cell) -> Optional[bool]:
        """Ask ``receiver`` to leave its cell for ``sender``; whether it moved."""
        raise NotImplementedError

    async def pull(self, sender: int, receiver: int, cell: Cell) -> Optional[bool]:
        """Ask ``receiver`` to follow into ``cell``, the cell ``sender`` is leaving."""
        raise NotImplementedError

    def awaits_answer(self, robot: int) -> bool:
        """Whether ``robot`` asked (or pulled) and waits for the answer (overheard)."""
        raise NotImplementedError


class Negotiator:
    """One robot's side of the protocol: its own order, and what its neighbours said."""

    def __init__(self, robot: int, gmap: GridMap, field_of: Callable[[Cell], np.ndarray],
                 swap: bool, hindrance: bool):
        self.robot = robot
        self.ways = gmap.adjacency()
        self.field_of = field_of  # goal -> distance field (the map is everyone's to read)
        self.swap, self.hindrance = swap, hindrance

    def begin(self, me: Hello, order: Sequence[int], cluster: Mapping[int, Hello],
              sensed: Mapping[Cell, int], walls: FrozenSet[Cell], link: Link) -> None:
        """Start a step.

        ``cluster`` is every hello heard (this robot's included), ``sensed`` the
        robots its sensor sees within two moves (silent ones too), ``walls`` the
        parked dead ends (:func:`gatgs_ros.core.pibt.parked_dead_ends`).
        """
        self.cell, self.order = me.cell, list(order)
        self.cluster = dict(cluster)
        self.occupant = dict(sensed)
        self.occupant.update({h.cell: h.robot for h in cluster.values()})
        self.link = link
        self.neighbours = list(me.heard)
        self.walls = walls
        self.reserved: Dict[Cell, int] = {}
        self.planned: Set[int] = set()
        self.action: Optional[int] = None
        self.closes = False  # it takes the cell of a robot still waiting for an answer

    # what the others tell it
    def on_reserve(self, sender: int, cell: Cell) -> None:
        """Take a neighbour's reservation of ``cell``: it is planned, nobody else takes it."""
        self.reserved[cell] = sender
        self.planned.add(sender)

    async def on_request(self, asker: int, asker_cell: Cell) -> bool:
        """``asker`` reserved this robot's cell: plan now, never into ``asker_cell``."""
        self.reserved[self.cell] = asker
        self.planned.add(asker)
        return await self.plan(asker_cell)

    def on_pull(self, puller: int, cell: Cell) -> bool:
        """Follow ``puller`` into ``cell`` if this robot's order has that move; whether it did."""
        self.planned.add(puller)
        move = action_between(self.cell, cell)
        if self.action is None and cell not in self.reserved and move in self.order:
            self._reserve(cell, move)
            self.closes = True
            return True
        return False

    def is_planned(self) -> bool:
        """Whether this robot has its move for the step."""
        return self.action is not None

    def moves(self) -> bool:
        """Whether its plan leaves its cell."""
        return self.action is not None and self.action != STAY

    def leaves_for(self) -> Optional[int]:
        """Return the robot that stood at step start on the cell this one moves into, if any."""
        if not self.moves():
            return None
        dr, dc = DELTAS[self.action]
        return self.occupant.get((self.cell[0] + dr, self.cell[1] + dc))

    def follower(self) -> Optional[int]:
        """Return the robot that reserved this robot's cell (it moves in once this one left)."""
        k = self.reserved.get(self.cell)
        return None if k is None or k == self.robot else k

    # planning
    def _field(self, robot: int) -> Optional[np.ndarray]:
        """Return a robot's goal-distance field; ``None`` for one that did not say hello."""
        hello = self.cluster.get(robot)
        return None if hello is None else self.field_of(hello.goal)

    def _unplanned(self, robot: int) -> bool:
        return robot not in self.planned and robot != self.robot

    def _reserve(self, cell: Cell, action: int) -> None:
        self.reserved[cell] = self.robot
        self.action = action
        self.planned.add(self.robot)
        self.link.announce(self.robot, self.neighbours, cell)

    def _in_the_way(self, cell: Cell) -> int:
        count = 0
        for u in self.ways.get(cell, ()):
            k = self.occupant.get(u)
            f = self._field(k) if k is not None and self._unplanned(k) else None
            if f is not None and field_distance(f, cell) < field_distance(f, u):
                count += 1
        return count

    def _swap_partner(self, choices: Sequence[int]) -> Optional[int]:
        here, best = self.cell, first_cell(self.ways, self.cell, choices)
        mine = self._field(self.robot)
        j = self.occupant.get(best)
        theirs = self._field(j) if j is not None and self._unplanned(j) else None
        if theirs is not None and swap_required(self.ways, self.walls, mine, theirs, here, best) \
                and swap_possible(self.ways, self.walls, best, here):
            return j
        if best != here:
            for u in self.ways.get(here, ()):
                k = self.occupant.get(u)
                theirs = self._field(k) if k is not None and u != best else None
                if theirs is not None \
                        and swap_required(self.ways, self.walls, theirs, mine, here, best) \
                        and swap_possible(self.ways, self.walls, best, here):
                    return k
        return None

    async def plan(self, barred: Optional[Cell] = None) -> bool:
        """Plan this robot by PIBT (a session's root when ``barred`` is ``None``); moved or not."""
        here = self.cell
        choices = self.order
        if self.hindrance:
            choices = rank_by_hindrance(self.ways, here, choices, self._field(self.robot),
                                        self._in_the_way)
        partner = self._swap_partner(choices) if self.swap else None
        if partner is not None:
            choices = list(reversed(choices))
        for a in choices:
            dr, dc = DELTAS[a]
            cell = (here[0] + dr, here[1] + dc)
            if cell in self.reserved or (a != STAY and cell not in self.ways) or cell == barred:
                continue
            self._reserve(cell, a)
            k = self.occupant.get(cell)
            if k is not None and self._unplanned(k):
                self.planned.add(k)  # it plans now, answered or not
                if not await self.link.ask(self.robot, k, here):
                    continue  # it cannot leave (or is silent): the next choice
            elif k is not None and k != self.robot and self.link.awaits_answer(k):
                self.closes = True  # it may close a rotation round the robots still asking
            if partner is not None and partner not in self.planned \
                    and here not in self.reserved:
                await self.link.pull(self.robot, partner, here)  # it says if it follows
            return True
        self._reserve(here, STAY)
        return False


@dataclass
class Tally:
    """Messages one step of negotiation sent, by kind and by sender, and its rounds.

    A broadcast to a robot's neighbours (hello, view, reserve) is one message, as it
    is one publication on the wire.
    """

    sent: Dict[str, List[int]]
    rounds: int = 0  # the longest cluster's message rounds (hello, its sequence, confirming)
    clusters: int = 0

    @classmethod
    def empty(cls, n: int) -> "Tally":
        """Return a tally for ``n`` robots with nothing sent."""
        return cls({k: [0] * n for k in KINDS})

    def per_robot(self) -> List[int]:
        """Every robot's messages sent, all kinds."""
        return [sum(col) for col in zip(*self.sent.values())]

    def total(self, kind: str) -> int:
        """All messages of one ``kind``."""
        return sum(self.sent[kind])


@dataclass
class LocalLink(Link):
    """Direct calls between negotiators in one process, counting every message."""

    robots: Dict[int, Negotiator]
    tally: Tally
    silent: FrozenSet[int] = frozenset()
    crashing: FrozenSet[int] = frozenset()
    asking: Set[int] = field(default_factory=set)  # the robots waiting for an answer
    sequence: int = 0  # the messages of the current cluster that wait on each other
    overheard: Set[int] = field(default_factory=set)  # the cluster's robots heard reserving

    def announce(self, sender: int, receivers: Sequence[int], cell: Cell) -> None:
        """Deliver a reservation to every listening neighbour: one broadcast, no round."""
        self.tally.sent["reserve"][sender] += 1 if receivers else 0
        self.overheard.add(sender)
        for r in receivers:
            if r not in self.silent:
                self.robots[r].on_reserve(sender, cell)

    async def ask(self, sender: int, receiver: int, sender_cell: Cell) -> Optional[bool]:
        """Request and (unless the receiver is silent) reply."""
        self.tally.sent["request"][sender] += 1
        self.sequence += 1
        if receiver in self.silent:
            return None
        self.asking.add(sender)
        moved = await self.robots[receiver].on_request(sender, sender_cell)
        self.asking.discard(sender)
        if receiver in self.crashing:  # dies before it replies: it moves nowhere
            self.robots[receiver].action = STAY
            self.silent = self.silent | {receiver}
            return None
        self.tally.sent["reply"][receiver] += 1
        self.sequence += 1
        return moved

    async def pull(self, sender: int, receiver: int, cell: Cell) -> Optional[bool]:
        """Ask the swap partner to follow; it answers whether it did."""
        self.tally.sent["pull"][sender] += 1
        self.sequence += 1
        if receiver in self.silent:
            return None
        self.tally.sent["reply"][receiver] += 1
        self.sequence += 1
        self.asking.add(sender)
        followed = self.robots[receiver].on_pull(sender, cell)
        self.asking.discard(sender)
        return followed

    def awaits_answer(self, robot: int) -> bool:
        """Whether ``robot`` waits on a request or pull (a robot in the call chain)."""
        return robot in self.asking


def run_now(coroutine):
    """Run a coroutine that never waits (every message answered at once): its value."""
    try:
        coroutine.send(None)
    except StopIteration as done:
        return done.value
    coroutine.close()
    raise RuntimeError("a negotiation waited on something in process")


def within_two_moves(ways: Mapping[Cell, Sequence[Cell]], cell: Cell,
                     occupant: Mapping[Cell, int]) -> List[int]:
    """Return the robots of ``occupant`` (cell -> id) within two moves of ``cell``, ascending."""
    seen, frontier = {cell}, [cell]
    for _ in range(2):
        frontier = [u for c in frontier for u in ways.get(c, ()) if u not in seen]
        seen.update(frontier)
    return sorted(occupant[c] for c in seen if c in occupant and c != cell)


def neighbour_ids(ways: Mapping[Cell, Sequence[Cell]],
                  positions: Sequence[Cell]) -> List[List[int]]:
    """Each robot's neighbours: the robots within two moves of it, ids ascending."""
    occupant = {p: i for i, p in enumerate(positions)}
    return [within_two_moves(ways, p, occupant) for p in positions]


def clusters_of(hellos: Mapping[int, Hello]) -> Dict[int, Dict[int, Hello]]:
    """Each robot's cluster: the hellos of the robots linked to it by chains of heard ones."""
    out: Dict[int, Dict[int, Hello]] = {}
    for start in hellos:
        if start in out:
            continue
        cluster, frontier = {start: hellos[start]}, [start]
        while frontier:
            frontier = [r for at in frontier for r in hellos[at].heard
                        if r in hellos and r not in cluster]
            cluster.update((r, hellos[r]) for r in frontier)
        for r in cluster:
            out[r] = cluster
    return out


def negotiate_step(gmap: GridMap, positions: Sequence[Cell], preferences: Sequence[Sequence[int]],
                   waiting: Sequence[int], base: Sequence[int], goals: Sequence[Cell],
                   field_of: Callable[[Cell], np.ndarray], swap: bool = True,
                   hindrance: bool = False,
                   silent: FrozenSet[int] = frozenset(),
                   crashing: FrozenSet[int] = frozenset()) -> Tuple[List[int], Tally]:
    """Return one step's actions negotiated robot to robot, and the messages it took.

    The same inputs as :func:`gatgs_ros.core.pibt.pibt_step` with the priority
    order given as its parts (``waiting``, ``base``; ties by id) and each goal's
    distance field from ``field_of``; ``silent`` robots send and answer nothing
    (dead or too slow): they stay; ``crashing`` robots die when asked to move,
    after negotiating with their own neighbours but before they reply.  Without
    either, the actions equal central PIBT's.
    """
    n = len(positions)
    pos = [(int(p[0]), int(p[1])) for p in positions]
    goal_of = [(int(g[0]), int(g[1])) for g in goals]
    ways = gmap.adjacency()
    tally = Tally.empty(n)
    near = neighbour_ids(ways, pos)
    talking = [i for i in range(n) if i not in silent]
    hellos = {i: Hello(i, pos[i], goal_of[i], int(waiting[i]), int(base[i]),
                       tuple(r for r in near[i] if r not in silent)) for i in talking}
    for i in talking:  # one broadcast to the robots sensed near (the cluster overhears)
        tally.sent["hello"][i] += 1 if near[i] else 0
        tally.sent["view"][i] += 1 if near[i] else 0  # and one of the cluster it made of them
    known = clusters_of(hellos)
    walls = parked_dead_ends(ways, pos, goal_of)  # grid_sim's map update, over ROS
    robots = {i: Negotiator(i, gmap, field_of, swap, hindrance) for i in talking}
    link = LocalLink(robots, tally, frozenset(silent), frozenset(crashing))
    for i in talking:
        robots[i].begin(hellos[i], preferences[i], known[i], {pos[r]: r for r in near[i]},
                        walls, link)
    done: Set[int] = set()
    for i in sorted(talking, key=lambda r: hellos[r].rank):
        if i in done:
            continue
        cluster = sorted(known[i].values(), key=lambda h: h.rank)
        done.update(h.robot for h in cluster)
        link.sequence, link.overheard = 0, set()
        holder = cluster[0].robot
        for h in cluster:  # the turn goes round the cluster in priority order
            r = h.robot
            if r != holder:
                if r in link.overheard:
                    continue
                tally.sent["turn"][holder] += 1
                link.sequence += 1
                holder = r
            if not robots[r].is_planned():
                run_now(robots[r].plan())
        tally.rounds = max(tally.rounds, 1 + link.sequence)
        tally.clusters += 1
    confirmed, confirm_rounds = _confirm(robots, link.silent, tally)
    tally.rounds += confirm_rounds
    actions = [STAY] * n
    for i in confirmed:
        actions[i] = robots[i].action
    return actions, tally


def _confirm(robots: Mapping[int, Negotiator], silent: FrozenSet[int],
             tally: Tally) -> Tuple[Set[int], int]:
    """Return the robots whose moves stand, and the rounds it took to tell them.

    A robot moves only into a cell that was free at step start or whose occupant
    said it *left*; a robot says so once its own move stands.  Chains stand from
    their free front back; a rotation stands when the *probe* of the robot that
    closed it (took the cell of one still waiting for an answer) comes back round.  A
    silent robot says nothing, so whoever waits on it stays: safe whatever fails.
    """
    alive = {i: r for i, r in robots.items() if i not in silent}
    standing: Set[int] = set()
    probe_rounds = 0
    for y, robot in alive.items():
        if not (robot.closes and robot.moves()):
            continue
        tally.sent["probe"][y] += 1
        at, hops = robot.leaves_for(), 1
        while at is not None and at != y and at in alive and alive[at].moves():
            tally.sent["probe"][at] += 1
            at, hops = alive[at].leaves_for(), hops + 1
        if at == y:
            standing.add(y)
        probe_rounds = max(probe_rounds, hops)
    wave = [i for i, r in alive.items() if r.moves() and r.leaves_for() is None]
    wave += sorted(standing)
    standing.update(wave)
    waves = 0
    while wave:
        waves += 1
        after = []
        for x in wave:
            w = alive[x].follower()
            if w is None:
                continue
            tally.sent["left"][x] += 1
            if w in alive and w not in standing and alive[w].leaves_for() == x:
                standing.add(w)
                after.append(w)
        wave = after
    standing.update(i for i, r in alive.items() if not r.moves())
    return standing, probe_rounds + waves
