"""The bookkeeping of one ``grid_sim`` episode, free of ROS so it can be tested alone.

The node feeds it what arrives (:meth:`EpisodeBook.offer`) and asks it what to do
(:meth:`EpisodeBook.waiting_for`, :meth:`EpisodeBook.close_step`).  Rules:

* **Who may speak for a robot.**  The first instance id heard for a robot owns
  it.  A message from another instance is a duplicate and rejected, unless the
  owner is *lost* (it missed a deadline and has said nothing since): then the
  new instance takes over, which is how a restarted agent rejoins.
* **Rejections** (each counted by reason, the first few kept with details):
  ``unknown_robot`` (id not in the case, or the topic of another robot),
  ``stale_step`` (a step already closed), ``future_step``, ``duplicate_id``
  (second instance), ``repeated_step`` (the owner reporting the same step
  twice), and a malformed message (:func:`~.protocol.check_action`:
  ``bad_action``, ``bad_mode``, ``bad_ids``, ``bad_counters``, ``bad_value``,
  ``bad_instance``), checked before anything else of it is believed: it claims
  no robot and the robot counts as not having reported.  The node refuses some
  messages before they reach :meth:`EpisodeBook.offer` and counts them here too
  (:meth:`EpisodeBook.refuse`): ``not_started`` (before step 0: no robot has been
  asked yet), ``other_episode``, ``unsigned`` and ``bad_signature``.
* **Preferences.**  Each accepted report's full action order goes to ``advance``
  beside the actions (``None`` for a robot that sent none, did not report or was
  forced to stay: the PIBT shield then lets it take only its action).
* **Deadlines.**  A live robot that has not reported when the step's deadline
  passes stays that step, is logged as a miss and becomes lost; lost robots are
  not waited for.  Any message from a lost robot's instance (even a stale one)
  makes it live again, so a slow robot (or one whose link came back) is waited
  for at the next step; every return of a lost robot is recorded as a rejoin.
* **Counting.**  Transfers are what requesters report in ``received_from``; a
  replier reports whom it served for step ``t - 1`` in its step ``t`` action (and
  in the final report round), and :meth:`cross_check` matches the two.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Set, Tuple

from gatgs_ros.core.grid import STAY, Cell

from .protocol import MESSAGE_KINDS, check_action

REJECT_REASONS = ("unknown_robot", "stale_step", "future_step", "duplicate_id",
                  "repeated_step", "bad_action", "bad_mode", "bad_ids", "bad_counters",
                  "bad_value", "bad_instance", "not_started", "other_episode", "unsigned",
                  "bad_signature")
Preferences = Optional[Tuple[int, ...]]


@dataclass
class RobotRecord:
    """What the simulator knows about one robot's participation."""

    owner: Optional[str] = None
    lost: bool = False
    transfers: int = 0
    requests_sent: int = 0
    requests_failed: int = 0
    requests_timed_out: int = 0
    misses: List[int] = field(default_factory=list)
    # Every step the robot did not report for (missed, or lost and not waited for).
    absent: List[int] = field(default_factory=list)
    rejoins: List[Tuple[int, str]] = field(default_factory=list)
    modes: List[int] = field(default_factory=list)
    # The step of each entry of ``modes`` (a robot absent for a while has gaps).
    mode_steps: List[int] = field(default_factory=list)
    decide_s: List[float] = field(default_factory=list)
    # What the robot last said it rejected itself (RobotAction.rejected).
    reported_rejected: int = 0


class EpisodeBook:
    """Positions, reports and counts of one lock-step episode (see the module doc).

    ``advance(positions, actions, preferences) -> new positions`` is the world's
    step (the shield, :class:`gatgs_ros.core.arbiter.Arbiter`, then the moves),
    given by the caller so the node and the in-process simulator share it;
    ``preferences[i]`` is robot ``i``'s reported order or ``None``.  A robot's
    counters may not exceed ``max_requests_per_peer`` times the other robots.
    """

    def __init__(self, starts: Sequence[Cell], goals: Sequence[Cell], time_limit: int,
                 advance: Callable[[List[Cell], List[int], List[Preferences]], List[Cell]],
                 keep_rejections: int = 20, max_requests_per_peer: int = 1000,
                 run_to_limit: bool = False):
        self.goals = [tuple(map(int, g)) for g in goals]
        self.run_to_limit = bool(run_to_limit)
        self.positions = [tuple(map(int, s)) for s in starts]
        self.trajectories = [[p] for p in self.positions]
        self.num_robots = len(self.positions)
        self.time_limit = int(time_limit)
        self.max_requests = int(max_requests_per_peer) * max(1, self.num_robots - 1)
        self._advance = advance
        self.step = 0
        self.final_round = False
        self.robots = [RobotRecord() for _ in range(self.num_robots)]
        self.actions: Dict[int, int] = {}
        self.preferences: Dict[int, Preferences] = {}
        self.messages = Counter({kind: 0 for kind in MESSAGE_KINDS})
        self.rejections = Counter({reason: 0 for reason in REJECT_REASONS})
        self.rejection_samples: List[dict] = []
        self._keep = int(keep_rejections)
        # Multisets of (step, requester, replier): one entry per feature.
        self.received: Counter = Counter()
        self.served: Counter = Counter()
        self.reported_served: Set[Tuple[int, int]] = set()  # (replier, step) reports seen
        self.shielded_moves = 0

    # -- state -------------------------------------------------------------

    def at_goal(self) -> List[bool]:
        """Whether each robot stands on its goal now."""
        return [p == g for p, g in zip(self.positions, self.goals)]

    def success(self) -> bool:
        """Whether every robot is at its goal."""
        return all(self.at_goal())

    def finished(self) -> bool:
        """Tell whether the episode is over.

        Over at success (unless it runs to its limit, as a lifelong one does) or at
        the time limit.
        """
        return (self.success() and not self.run_to_limit) or self.step >= self.time_limit

    def waiting_for(self) -> Set[int]:
        """Live robots that have not reported for the current step."""
        return {i for i, r in enumerate(self.robots) if not r.lost and i not in self.actions}

    def all_reported(self) -> bool:
        """Whether some robot is live and every live robot reported for the current step.

        Called on every action, so it stops at the first robot still awaited
        (:meth:`waiting_for` builds the whole set).
        """
        live = False
        for i, robot in enumerate(self.robots):
            if not robot.lost:
                if i not in self.actions:
                    return False
                live = True
        return live

    # -- messages ----------------------------------------------------------

    def count(self, kind: str, n: int = 1) -> None:
        """Count ``n`` protocol messages of ``kind``."""
        self.messages[kind] += int(n)

    def _reject(self, reason: str, msg: dict, topic_robot: Optional[int]) -> Tuple[bool, str]:
        self.rejections[reason] += 1
        if len(self.rejection_samples) < self._keep:
            self.rejection_samples.append({
                "reason": reason, "sim_step": self.step, "topic_robot": topic_robot,
                "robot_id": msg["robot_id"], "step": msg["step"],
                "instance_id": str(msg["instance_id"])[:64]})
        return False, reason

    def refuse(self, reason: str, msg: dict, topic_robot: Optional[int]) -> Tuple[bool, str]:
        """Count an action message the node rejected before offering it (``reason``)."""
        self.count("action")
        return self._reject(reason, msg, topic_robot)

    def offer(self, msg: dict, topic_robot: Optional[int] = None) -> Tuple[bool, str]:
        """Take one action message (a :func:`~.protocol.action_summary` dict).

        ``topic_robot`` is the robot whose topic it came on (``None``: a topic of
        no robot in the case).  Returns ``(accepted, reason)``.
        """
        self.count("action")
        rid = msg["robot_id"]
        if topic_robot is None or rid != topic_robot or not 0 <= rid < self.num_robots:
            return self._reject("unknown_robot", msg, topic_robot)
        malformed = check_action(msg, self.num_robots, self.max_requests)
        if malformed is not None:
            return self._reject(malformed, msg, topic_robot)
        robot = self.robots[rid]
        instance = msg["instance_id"]
        step = msg["step"]
        if instance != robot.owner and robot.owner is not None and not robot.lost:
            if step < self.step:
                return self._reject("stale_step", msg, topic_robot)
            return self._reject("duplicate_id", msg, topic_robot)
        # Here the instance owns the robot, speaks first, or takes a lost robot over.
        if robot.lost:  # back: a restart, or the same instance whose link came back
            robot.rejoins.append((self.step, instance))
        robot.owner = instance
        robot.lost = False
        if step < self.step:
            return self._reject("stale_step", msg, topic_robot)
        if step > self.step:
            return self._reject("future_step", msg, topic_robot)
        if rid in self.actions:
            return self._reject("repeated_step", msg, topic_robot)
        action = int(msg["action"])
        order = tuple(int(a) for a in msg["preferences"])
        robot.reported_rejected = int(msg.get("rejected", 0))
        self.actions[rid] = action if not self.final_round else STAY
        if order and not self.final_round:
            self.preferences[rid] = order
        for requester in msg["served_to"]:
            self.served[(step - 1, int(requester), rid)] += 1
        self.reported_served.add((rid, step - 1))
        if not self.final_round:
            robot.transfers += len(msg["received_from"])
            robot.requests_sent += msg["requests_sent"]
            robot.requests_failed += msg["requests_failed"]
            robot.requests_timed_out += msg["requests_timed_out"]
            robot.modes.append(int(msg["mode"]))
            robot.mode_steps.append(step)
            robot.decide_s.append(float(msg["decide_s"]))
            for replier in msg["received_from"]:
                self.received[(step, rid, int(replier))] += 1
            self.count("feature_request", msg["requests_sent"])
            replies = len(msg["received_from"]) + msg["requests_failed"] \
                - msg["requests_timed_out"]
            self.count("feature_reply", replies)
        return True, "accepted"

    # -- stepping ----------------------------------------------------------

    def close_step(self) -> Dict[str, object]:
        """End the current step: misses stay, shielding, moves; return what happened."""
        missed = sorted(self.waiting_for())
        for i in missed:
            self.robots[i].misses.append(self.step)
            self.robots[i].lost = True
        if self.final_round:
            self.actions, self.preferences = {}, {}
            return {"step": self.step, "missed": missed}
        for i, robot in enumerate(self.robots):
            if i not in self.actions:
                robot.absent.append(self.step)
        wanted = [self.actions.get(i, STAY) for i in range(self.num_robots)]
        orders = [self.preferences.get(i) for i in range(self.num_robots)]
        new_positions = self._advance(list(self.positions), wanted, orders)
        for i, (old, new) in enumerate(zip(self.positions, new_positions)):
            if new == old and wanted[i] != STAY:
                self.shielded_moves += 1
            self.trajectories[i].append(tuple(new))
        self.positions = [tuple(p) for p in new_positions]
        self.actions, self.preferences = {}, {}
        self.step += 1
        return {"step": self.step - 1, "missed": missed, "actions": wanted}

    def begin_final_round(self) -> None:
        """Switch to the report round after the last step (nothing moves)."""
        self.final_round = True

    # -- results -----------------------------------------------------------

    def cross_check(self) -> Dict[str, object]:
        """Match requesters' received transfers against repliers' served reports.

        A transfer whose replier never reported that step (it was lost) is
        ``unverified``, a reply served to a requester that never reported that
        step is ``served_to_absent``; otherwise every difference is listed.  ``served`` may
        exceed ``received`` only by replies that arrived after the requester's
        timeout: consistent means nothing was received unserved and no
        requester has more late replies than timed-out requests.
        """
        received = Counter({k: n for k, n in self.received.items()
                            if (k[2], k[0]) in self.reported_served})
        unverified = self.received - received
        # A requester absent at a step (its action never arrived, e.g. its link was
        # cut) cannot have reported what it received then.
        absent = {(i, t) for i, r in enumerate(self.robots) for t in r.absent}
        served = Counter({k: n for k, n in self.served.items() if (k[1], k[0]) not in absent})
        unreported = self.served - served
        not_served = received - self.served
        not_received = served - self.received
        late = Counter()
        for (_, requester, _), n in not_received.items():
            late[requester] += n
        explained = all(0 <= r < self.num_robots and n <= self.robots[r].requests_timed_out
                        for r, n in late.items())

        def listed(counter):
            return [[*k, n] for k, n in sorted(counter.items())]

        return {
            "received": sum(self.received.values()), "served": sum(self.served.values()),
            "matched": sum((self.received & self.served).values()),
            "received_not_served": listed(not_served),
            "served_not_received": listed(not_received),
            "unverified": listed(unverified),
            "served_to_absent": listed(unreported),
            "consistent": not not_served and explained,
        }

    def lost_robots(self) -> List[dict]:
        """Robots that missed steps: which, missed deadlines, absences, rejoins.

        ``absent_spans`` are the ``[first, last]`` runs of steps the robot stayed
        without reporting (after a missed deadline it is not waited for, so a
        robot cut off for a while misses one deadline and is absent for many steps).
        """
        out = []
        for i, r in enumerate(self.robots):
            if r.misses or r.rejoins:
                spans: List[List[int]] = []
                for t in r.absent:
                    if spans and spans[-1][1] == t - 1:
                        spans[-1][1] = t
                    else:
                        spans.append([t, t])
                out.append({"robot": i, "first_missed_step": r.misses[0] if r.misses else None,
                            "missed_steps": list(r.misses),
                            "absent_steps": len(r.absent), "absent_spans": spans,
                            "rejoined": [{"step": s, "instance_id": inst}
                                         for s, inst in r.rejoins],
                            "lost_at_end": r.lost})
        return out
