"""The ``grid_sim`` executable: steps the shared grid in lock-step with the robots.

For step ``t`` it tells each robot only what its sensor sees (position, FOV
obstacles, ids and offsets of the robots in its FOV), waits for every live
robot's action (and preference order) or the step deadline, makes the moves safe
with one :class:`gatgs_ros.core.arbiter.Arbiter` per episode (the in-process
simulator's shield: ``idle`` on the actions, ``pibt`` on the preference orders;
parameter ``shield``, "" = ``config/sim.yaml``'s) and moves the robots.  It
publishes ``/clock`` (sim time = step), ``/markers`` and ``/episode_status``,
stops at success or at the time limit (3 x the expert's makespan by default,
paper section 5.3), runs one report round so repliers can tell what they served
for the last step, and writes the result JSON (with the ``shield`` settings).  The
bookkeeping (who may speak, rejections, counts, cross-check) is
:class:`~gatgs_ros.ros.episode.EpisodeBook`; this node only moves messages.

Exit codes: 0 every robot reached its goal, 1 a failed episode (time limit, the
robots never showed up, or a signal stopped it mid-way: the partial result is
still written), 2 bad input.  A signal before step 0 is a clean stop (0).
"""

from __future__ import annotations

import json
import re
import statistics
import sys
import time
from pathlib import Path
from typing import List, Optional

from builtin_interfaces.msg import Time
from gatgs_msgs.msg import EpisodeStatus, RobotAction, RobotSense
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from gatgs_ros.config import load_config, load_node_config
from gatgs_ros.core import metrics
from gatgs_ros.core.arbiter import Arbiter, ShieldSettings
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.reference import episode_time_limit, expert_reference
from gatgs_ros.core.shielding import apply_actions

from . import protocol
from .case_source import CaseInputError, describe, load_case
from .episode import EpisodeBook
from .markers import episode_markers
from .node_runtime import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, NodeExit, run_node
from .params import UnknownParameterError, check_overrides, declare_config

ACTION_TOPIC_RE = re.compile(r"^/robot_(\d+)/action$")


def percentile(values: List[float], q: float) -> Optional[float]:
    """Return the ``q``-quantile (0..1) by nearest rank, ``None`` for no values."""
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, int(round(q * (len(ordered) - 1)))))]


class GridSimNode(Node):
    """The shared world (see the module doc)."""

    def __init__(self):
        defaults = load_node_config("grid_sim")
        super().__init__("grid_sim",
                         start_parameter_services=bool(defaults["parameter_services"]),
                         parameter_overrides=list(protocol.LEAN_NODE_OVERRIDES))
        try:
            check_overrides(self, defaults, "grid_sim",
                            [p.name for p in protocol.LEAN_NODE_OVERRIDES])
        except UnknownParameterError as err:
            raise NodeExit(EXIT_BAD_INPUT, str(err))
        try:
            cfg = declare_config(self, defaults, {"fov": int})
        except Exception as err:  # noqa: BLE001 - any bad override is one clear line
            raise NodeExit(EXIT_BAD_INPUT, f"bad parameter: {err}")
        self.cfg = cfg
        sim_cfg = load_config("sim")
        try:
            self.shielding = ShieldSettings.from_config(sim_cfg["shielding"],
                                                        {"shield": cfg["shield"] or None})
        except ValueError as err:
            raise NodeExit(EXIT_BAD_INPUT, f"bad shield: {err}")
        self.exit_code = EXIT_OK
        self.stop_requested = False
        self.began = time.perf_counter()
        source = dict(map_file=cfg["map"], scen_file=cfg["scen"], agents=cfg["agents"],
                      preset=cfg["preset"], seed=cfg["seed"], case_index=cfg["case_index"])
        self.case_name = describe(**source)
        try:
            self.case = load_case(**source)
        except CaseInputError as err:
            raise NodeExit(EXIT_BAD_INPUT, f"bad case: {err}")
        from gatgs_ros.policy.observation import ObstacleWindows, fov_shape

        fov = cfg["fov"] or load_config("policy")["model"]["observation"]["fov"]
        try:
            self.fov = fov_shape(fov)
        except (ValueError, IndexError) as err:
            raise NodeExit(EXIT_BAD_INPUT, f"bad fov {fov}: {err}")
        self.windows = ObstacleWindows(self.case.gmap, self.fov)
        distances = DistanceCache(self.case.gmap)
        self.arbiter = Arbiter(self.shielding, self.case.gmap, self.case.goals, distances)
        self.expert = None
        if cfg["time_limit"] > 0:
            limit, self.limit_source = int(cfg["time_limit"]), "given"
        else:
            self.expert = expert_reference(self.case, distances)
            limit, self.limit_source = episode_time_limit(self.case, self.expert, distances,
                                                          sim_cfg)
        self.book = EpisodeBook(self.case.starts, self.case.goals, limit, self._advance,
                                int(cfg["keep_rejections"]))
        n = self.case.num_agents
        qos = protocol.step_qos(int(cfg["qos_depth"]))
        self.deadline_s = float(cfg["step_deadline_s"])
        self.map_pub = self.create_publisher(OccupancyGrid, protocol.MAP_TOPIC,
                                             protocol.latched_qos())
        self.status_pub = self.create_publisher(EpisodeStatus, protocol.STATUS_TOPIC,
                                                protocol.latched_qos())
        self.clock_pub = self.create_publisher(Clock, protocol.CLOCK_TOPIC, 10)
        self.marker_pub = self.create_publisher(MarkerArray, protocol.MARKERS_TOPIC, 1)
        self.sense_pubs = [self.create_publisher(RobotSense, protocol.sense_topic(i), qos,
                                                 event_callbacks=protocol.lean_pub())
                           for i in range(n)]
        self.action_subs = [
            self.create_subscription(RobotAction, protocol.action_topic(i),
                                     lambda msg, i=i: self._on_action(msg, i), qos,
                                     event_callbacks=protocol.lean_sub())
            for i in range(n)]
        self._stranger_subs = {}
        self._logged = {}
        self.step_wall: List[float] = []
        self.sim_busy: List[float] = []  # per step: this node's own work, seconds
        self._step_began = 0.0
        self._busy = 0.0
        self._startup_s = None
        self.result = None
        self._finished_at = None
        self._state = "startup"
        self._publish_map()
        self._publish_status(EpisodeStatus.STATE_WAITING, "waiting for robots")
        poll = float(cfg["graph_poll_s"])
        self._startup_timer = self.create_timer(poll, self._check_startup)
        # One-shot deadlines (reset when a step begins, cancelled when it ends): the
        # step deadline and the shorter one of the final report round.
        self._deadline_timer = self.create_timer(self.deadline_s, self._on_deadline,
                                                 autostart=False)
        self._report_timer = self.create_timer(float(cfg["final_report_timeout_s"]),
                                               self._on_deadline, autostart=False)
        self._next_timer = None
        self._scan_timer = self.create_timer(float(cfg["graph_scan_period_s"]),
                                             self._scan_graph)
        self._linger_timer = None
        self._init_s = time.perf_counter() - self.began
        self.get_logger().info(
            f"grid_sim started: {self.case_name}, {self.case.gmap.height}x"
            f"{self.case.gmap.width}, {n} robots, time limit {limit} ({self.limit_source}), "
            f"FOV {self.fov[0]}x{self.fov[1]}, shield {self.shielding.shield}")

    # -- world -----------------------------------------------------------------

    def _advance(self, positions, actions, preferences):
        safe = self.arbiter.resolve(positions, actions, preferences)
        return apply_actions(positions, safe)

    def _stamp(self) -> Time:
        return Time(sec=int(self.book.step), nanosec=0)

    def _publish_map(self) -> None:
        msg = OccupancyGrid()
        protocol.grid_to_occupancy(self.case.gmap.grid, msg)
        msg.header.stamp = self._stamp()
        self.map_pub.publish(msg)
        self.book.count("map")

    def _publish_status(self, state: int, message: str) -> None:
        self.status_pub.publish(EpisodeStatus(
            state=state, step=self.book.step, time_limit=self.book.time_limit,
            num_agents=self.book.num_robots, agents_at_goal=sum(self.book.at_goal()),
            message=message))
        self.book.count("episode_status")

    def _publish_world(self) -> None:
        self.clock_pub.publish(Clock(clock=self._stamp()))
        self.book.count("clock")
        if self.marker_pub.get_subscription_count() > 0:
            self.marker_pub.publish(episode_markers(
                self.book.positions, self.book.goals, self.book.trajectories,
                self.case.gmap.height, self._stamp(), int(self.cfg["marker_path_tail"])))
            self.book.count("markers")

    # -- startup ---------------------------------------------------------------

    def _missing(self) -> List[int]:
        return [i for i in range(self.book.num_robots)
                if self.action_subs[i].get_publisher_count() == 0
                or self.sense_pubs[i].get_subscription_count() == 0]

    def _check_startup(self) -> None:
        missing = self._missing()
        waited = time.perf_counter() - self.began - self._init_s
        if not missing:
            self._startup_timer.cancel()
            self._startup_s = waited
            self.get_logger().info(f"all {self.book.num_robots} robots connected after "
                                   f"{waited:.1f} s: step 0")
            self._state = "running"
            self._begin_step()
        elif waited > float(self.cfg["startup_timeout_s"]):
            self._startup_timer.cancel()
            self.get_logger().error(f"startup timeout: robots {missing} never connected")
            self._finish(EpisodeStatus.STATE_FAILED, f"robots {missing} never connected",
                         startup_missing=missing)

    # -- stepping --------------------------------------------------------------

    def _begin_step(self) -> None:
        book = self.book
        self._step_began = time.perf_counter()
        if not book.final_round:
            self._publish_status(EpisodeStatus.STATE_RUNNING, f"step {book.step}")
        from gatgs_ros.policy.observation import visible_neighbours

        seen = visible_neighbours(book.positions, self.fov)
        windows = self.windows(*zip(*book.positions)) if book.num_robots else []
        timer = self._report_timer if book.final_round else self._deadline_timer
        deadline = float(self.cfg["final_report_timeout_s"]) if book.final_round \
            else self.deadline_s
        for i, pub in enumerate(self.sense_pubs):
            msg = RobotSense()
            protocol.fill_sense(msg, book.step, i, book.positions[i], windows[i], seen[i],
                                deadline, book.final_round)
            pub.publish(msg)
        book.count("sense", book.num_robots)
        timer.reset()
        self._busy = time.perf_counter() - self._step_began

    def _on_action(self, msg: RobotAction, topic_robot: Optional[int]) -> None:
        summary = protocol.action_summary(msg)
        robot = self.book.robots[topic_robot] if topic_robot is not None \
            and topic_robot < self.book.num_robots else None
        rejoins = len(robot.rejoins) if robot is not None else 0
        ok, reason = self.book.offer(summary, topic_robot)
        if not ok:
            self._log_rejection(reason, summary, topic_robot)
        if robot is not None and len(robot.rejoins) > rejoins:
            self.get_logger().info(f"robot {topic_robot} rejoined at step {self.book.step} "
                                   f"(instance {robot.owner})")
        if self._state == "running" and not self.book.waiting_for() \
                and self.book.live_count() > 0:
            self._end_step(timed_out=False)

    def _log_rejection(self, reason: str, summary: dict, topic_robot) -> None:
        seen = self._logged.get(reason, 0) + 1
        self._logged[reason] = seen
        if seen <= int(self.cfg["log_rejections"]) or seen % int(self.cfg["log_every"]) == 0:
            where = "a topic of no robot in the case" if topic_robot is None \
                else protocol.action_topic(topic_robot)
            self.get_logger().warning(
                f"rejected ({reason}, #{seen}): action of robot {summary['robot_id']} for "
                f"step {summary['step']} on {where} from instance "
                f"{summary['instance_id']!r} (sim step {self.book.step})")

    def _on_deadline(self) -> None:
        self._deadline_timer.cancel()
        self._report_timer.cancel()
        if self._state == "running":
            self._end_step(timed_out=True)

    def _end_step(self, timed_out: bool) -> None:
        self._deadline_timer.cancel()
        self._report_timer.cancel()
        ended = time.perf_counter()
        book = self.book
        final = book.final_round
        closed = book.close_step()
        if closed["missed"]:
            what = "report" if final else "action"
            self.get_logger().warning(
                f"step {closed['step']}: no {what} from robots {closed['missed']} before the "
                f"{'report' if final else 'step'} deadline: "
                f"{'they stay' if not final else 'unreported'}; not waited for until they "
                "speak again")
        if final:
            self._state = "done"
            self._write_result()
            return
        self._publish_world()
        self.step_wall.append(time.perf_counter() - self._step_began)
        self.sim_busy.append(self._busy + time.perf_counter() - ended)
        every = int(self.cfg["log_progress_every"])
        if every > 0 and book.step % every == 0:
            self.get_logger().info(f"step {book.step}: {sum(book.at_goal())}/"
                                   f"{book.num_robots} robots at their goals")
        if book.finished():
            book.begin_final_round()
        wait = float(self.cfg["step_period_s"]) - (time.perf_counter() - self._step_began)
        if wait > 0:
            self._state = "pausing"
            self._next_timer = self.create_timer(wait, self._resume)
        else:
            self._begin_step()

    def _resume(self) -> None:
        self.destroy_timer(self._next_timer)
        self._next_timer = None
        self._state = "running"
        self._begin_step()

    # -- strangers ---------------------------------------------------------------

    def _scan_graph(self) -> None:
        for name, _ in self.get_topic_names_and_types():
            match = ACTION_TOPIC_RE.match(name)
            if not match or name in self._stranger_subs:
                continue
            rid = int(match.group(1))
            if rid < self.book.num_robots:
                continue
            self.get_logger().warning(f"{name}: a robot that is not in the case; its "
                                      "messages are rejected")
            self._stranger_subs[name] = self.create_subscription(
                RobotAction, name, lambda msg: self._on_action(msg, None),
                protocol.step_qos(int(self.cfg["qos_depth"])))

    # -- the end ---------------------------------------------------------------

    def _write_result(self) -> None:
        success = self.book.success()
        state = EpisodeStatus.STATE_SUCCESS if success else EpisodeStatus.STATE_FAILED
        why = "every robot at its goal" if success else \
            f"time limit {self.book.time_limit} reached"
        self._finish(state, why)

    def on_interrupt(self) -> None:
        """Save what the episode got to when a signal stops it mid-way (exit code 1).

        Stopped before step 0 (still waiting for robots) it exits 0 and writes nothing.
        """
        if self._state not in ("done", "startup"):
            self._finish(EpisodeStatus.STATE_FAILED, f"interrupted at step {self.book.step}",
                         publish=False)

    def _finish(self, state: int, message: str, startup_missing=None,
                publish: bool = True) -> None:
        self._state = "done"
        self.exit_code = EXIT_OK if state == EpisodeStatus.STATE_SUCCESS else EXIT_FAILED
        self.result = self._result(state == EpisodeStatus.STATE_SUCCESS, message,
                                   startup_missing)
        path = self.cfg["result_file"]
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(json.dumps(self.result, indent=1) + "\n")
        r = self.result
        self.get_logger().info(
            f"episode {'SUCCESS' if r['success'] else 'FAILED'} ({message}): "
            f"{r['steps']} steps, makespan {r['makespan']}, flowtime {r['flowtime']}, "
            f"comm {r['comm_frequency']}, rejected {sum(r['rejected']['by_reason'].values())}, "
            f"lost {[x['robot'] for x in r['lost_robots']]}, "
            f"{r['wall']['steps_per_s'] or 0:.1f} steps/s"
            + (f"; result in {path}" if path else ""))
        if not publish:
            return
        self._publish_status(state, message)
        self._finished_at = time.perf_counter()
        self._linger_timer = self.create_timer(float(self.cfg["graph_poll_s"]), self._linger)

    def _linger(self) -> None:
        connected = any(p.get_subscription_count() > 0 for p in self.sense_pubs)
        if not connected or time.perf_counter() - self._finished_at \
                > float(self.cfg["shutdown_linger_s"]):
            self._linger_timer.cancel()
            self.stop_requested = True

    def _result(self, success: bool, message: str, startup_missing) -> dict:
        book = self.book
        goals = book.goals
        paths = book.trajectories
        flow = metrics.flowtime(paths, goals)
        expert = self.expert
        fv = None
        if success and expert is not None and expert.flowtime is not None:
            fv = metrics.flowtime_variation(flow, expert.flowtime)
        walls = self.step_wall
        total = sum(walls)
        cross = book.cross_check()
        return {
            "case": self.case_name, "map_size": [self.case.gmap.height, self.case.gmap.width],
            "num_agents": book.num_robots, "success": success, "message": message,
            "shield": self.shielding.as_dict(),
            "steps": book.step, "time_limit": book.time_limit,
            "time_limit_source": self.limit_source,
            "expert_makespan": None if expert is None else expert.makespan,
            "expert_flowtime": None if expert is None else expert.flowtime,
            "makespan": metrics.makespan(paths, goals), "flowtime": flow,
            "flowtime_variation": fv,
            "comm_frequency": sum(r.transfers for r in book.robots),
            "transfers_per_agent": [r.transfers for r in book.robots],
            "requests": {"sent": sum(r.requests_sent for r in book.robots),
                         "failed": sum(r.requests_failed for r in book.robots),
                         "timed_out": sum(r.requests_timed_out for r in book.robots)},
            "messages_by_kind": dict(book.messages),
            "cross_check": cross,
            "rejected": {"by_reason": dict(book.rejections),
                         "samples": list(book.rejection_samples)},
            "lost_robots": book.lost_robots(),
            "startup_missing": startup_missing or [],
            "shielded_moves": book.shielded_moves,
            "expert_steps_per_agent": [sum(1 for m in r.modes if m == RobotAction.MODE_EXPERT)
                                       for r in book.robots],
            "expert_guided_steps": [[t for t, m in zip(r.mode_steps, r.modes)
                                     if m == RobotAction.MODE_EXPERT] for r in book.robots],
            "trajectories": [[list(c) for c in p] for p in paths],
            "step_wall_s": walls,
            "wall": {"init_s": self._init_s, "connect_s": self._startup_s,
                     "episode_s": total,
                     "steps_per_s": (len(walls) / total) if total > 0 else None,
                     "step_median_s": statistics.median(walls) if walls else None,
                     "step_p95_s": percentile(walls, 0.95),
                     "sim_busy_median_s": statistics.median(self.sim_busy or [0.0]),
                     "decide_median_s": statistics.median(
                         [d for r in book.robots for d in r.decide_s] or [0.0])},
            "exit_code": EXIT_OK if success else EXIT_FAILED,
        }


def main(args=None) -> int:
    """Entry point of ``ros2 run gatgs_ros grid_sim``."""
    return run_node(GridSimNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
