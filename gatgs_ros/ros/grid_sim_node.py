"""The ``grid_sim`` executable: steps the shared grid in lock-step with the robots.

For step ``t`` it tells each robot only what its sensor sees (position, FOV
obstacles, ids and offsets of the robots in its FOV), waits for every live
robot's action (and preference order) or the step deadline, makes the moves safe
with one :class:`gatgs_ros.core.arbiter.Arbiter` per episode (the in-process
simulator's shield: ``idle`` on the actions, ``pibt`` on the preference orders;
parameter ``shield``) or, with ``arbitration:=negotiated``, applies and checks the
moves the robots negotiated (:mod:`.negotiated_world`), and moves the robots.  It
publishes ``/clock`` (sim time = step), ``/markers`` and ``/episode_status``,
stops at success or at the time limit (3 x the expert's makespan by default,
paper section 5.3), runs one report round so repliers can tell what they served
for the last step, and writes the result JSON (with the ``shield`` settings).  The
bookkeeping (who may speak, rejections, counts, cross-check) is
:class:`~gatgs_ros.ros.episode.EpisodeBook`; this node only moves messages.

Lifelong (``lifelong:=true``, ``time_limit:=N``): a robot that reaches its goal
takes its next one from ``tasks_file`` or the stream of ``task_seed``
(:class:`gatgs_ros.core.tasks.GoalTracker`, as the in-process simulator does), told
in its next sense (``goal_row``, ``goal_col``); the episode runs its horizon and the
result lists every goal reached and the throughput.

Every status and sense carries the episode id (``episode_id``; "" = a random one)
and, with a fleet key (``fleet_key_file``), a signature; an action of another
episode, or unsigned or wrongly signed with a key set, is rejected and counted.
A second grid_sim running an episode on the same domain is reported by both; the
one that started later stops with exit code 2 (:mod:`.domain_watch`, which also
records robots publishing on the domain that are not in the case).

Exit codes: 0 every robot reached its goal (lifelong: the horizon was run; serve
mode: stopped by a signal; a signal before step 0), 1 a failed episode (time limit,
the robots never showed up, or a signal stopped it mid-way: the partial result is
still written), 2 bad input or another episode on the domain that started first.
"""

from __future__ import annotations

import os
import sys
import threading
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
from gatgs_ros.core.arbiter import CENTRAL, NEGOTIATED, PIBT, Arbiter
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.episode_result import end_message, horizon_message
from gatgs_ros.core.reference import episode_time_limit, expert_reference
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.tasks import GoalTracker, TaskError, read_task_file, task_stream
from gatgs_ros.settings import sim_settings

from . import protocol
from .case_source import CaseInputError, describe, load_case
from .domain_watch import DomainWatch
from .episode import EpisodeBook
from .grid_sim_result import episode_result
from .markers import episode_markers
from .negotiated_world import NegotiatedWorld
from .node_runtime import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, NodeExit, run_node
from .params import UnknownParameterError, check_overrides, declare_config

# Serve mode's time limit when none is given: no end (2^31 - 1 steps).
SERVE_FOREVER = 2 ** 31 - 1


class GridSimNode(DomainWatch, Node):
    """The shared world (see the module doc).

    Start-up runs in steps: :meth:`_read_parameters`, :meth:`_load_world` (the
    case, the sensor, the shield), :meth:`_open_endpoints`, the map and a first
    status, then the expert reference (an ECBS solve, up to
    ``config/sim.yaml``'s ``expert_time_limit_s``) in a worker thread while the
    node already spins: it hears a second grid_sim, signals and strangers
    meanwhile.  :meth:`_check_startup` waits for it, then for every robot.
    """

    def __init__(self):
        defaults = load_node_config("grid_sim")
        super().__init__("grid_sim",
                         start_parameter_services=bool(defaults["parameter_services"]),
                         parameter_overrides=protocol.lean_node_overrides())
        self.began = time.perf_counter()
        self.started_s = time.time()
        self.exit_code = EXIT_OK
        self.stop_requested = False
        self.cfg = self._read_parameters(defaults)
        self.executor_kind = str(self.cfg["executor"])
        self._load_world()
        self._open_endpoints()
        self.step_wall: List[float] = []
        self.sim_busy: List[float] = []  # per step: this node's own work, seconds
        self._step_began = 0.0
        self._busy = 0.0
        self._init_s = None
        self._startup_s = None
        self.result = None
        self._finished_at = None
        self._linger_timer = None
        self._next_timer = None
        self._others = {}     # (started_s, episode_id) of other grid_sims -> what we did
        self._strangers = {}  # topic -> {"topic", "publishers", "first_seen_step"}
        self._logged = {}
        self._state = "preparing"
        self._publish_map()
        self._publish_status(EpisodeStatus.STATE_WAITING, "preparing the episode")
        self.expert = None
        self.limit_source = None
        self._reference_error = None
        self._reference = threading.Thread(target=self._solve_reference, daemon=True,
                                           name="expert_reference")
        self._reference.start()
        self._startup_timer = self.create_timer(float(self.cfg["graph_poll_s"]),
                                                self._check_startup)
        self.get_logger().info(
            f"grid_sim started: {self.case_name}, {self.case.gmap.height}x"
            f"{self.case.gmap.width}, {self.book.num_robots} robots, "
            f"FOV {self.fov[0]}x{self.fov[1]}, shield {self.shielding.shield} "
            f"({self.arbitration} arbitration), episode "
            f"{self.episode_id}, fleet key {'on' if self.key is not None else 'off'}")

    # -- start-up, in steps --------------------------------------------------------

    def _read_parameters(self, defaults) -> dict:
        """Declare and check the parameters; raise :class:`NodeExit` on bad ones."""
        try:
            check_overrides(self, defaults, "grid_sim", protocol.LEAN_NODE_OVERRIDE_NAMES)
        except UnknownParameterError as err:
            raise NodeExit(EXIT_BAD_INPUT, str(err))
        try:
            cfg = declare_config(self, defaults, {"fov": int})
        except Exception as err:  # noqa: BLE001 - any bad override is one clear line
            raise NodeExit(EXIT_BAD_INPUT, f"bad parameter: {err}")
        if cfg["episode_id"]:
            bad = protocol.check_token(cfg["episode_id"], "episode_id")
            if bad is not None:
                raise NodeExit(EXIT_BAD_INPUT, bad)
        self.episode_id = cfg["episode_id"] or protocol.new_episode_id()
        try:
            self.key = protocol.load_fleet_key(cfg["fleet_key_file"])
        except protocol.FleetKeyError as err:
            raise NodeExit(EXIT_BAD_INPUT, str(err))
        if cfg["result_file"]:
            folder = Path(cfg["result_file"]).resolve().parent
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise NodeExit(EXIT_BAD_INPUT, f"cannot create the result's folder {folder}: "
                               f"{err.strerror or err}")
            if Path(cfg["result_file"]).is_dir() or not os.access(folder, os.W_OK):
                raise NodeExit(EXIT_BAD_INPUT, f"cannot write the result file "
                               f"{cfg['result_file']}")
        return cfg

    def _load_world(self) -> None:
        """Load the case, the sensor and the shield; raise :class:`NodeExit` on bad ones."""
        cfg = self.cfg
        try:
            self.sim = sim_settings().with_shielding({"shield": cfg["shield"],
                                                      "arbitration": cfg["arbitration"]})
            self.shielding = self.sim.shielding
        except ValueError as err:
            raise NodeExit(EXIT_BAD_INPUT, f"bad shield: {err}")
        self.arbitration = self.shielding.arbitration if self.shielding.shield == PIBT \
            else CENTRAL  # who runs PIBT: this node, or the robots (negotiated)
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
        self.distances = DistanceCache(self.case.gmap)
        self.tracker = self._lifelong_tasks()
        self.serve = bool(cfg["serve"])
        if self.serve and self.tracker is not None:
            raise NodeExit(EXIT_BAD_INPUT, "serve:=true and lifelong:=true exclude each other "
                           "(goals over the action, or from tasks)")
        goals = self.case.goals if self.tracker is None else self.tracker.goals
        if self.serve:  # idle until a goal arrives: each robot's goal is its own cell
            goals = list(self.case.starts)
        self.arbiter = Arbiter(self.shielding, self.case.gmap, goals, self.distances)
        self.map_digest = protocol.map_digest(self.case.gmap.grid)
        self.case_digest = protocol.case_digest(self.case.gmap.grid, self.case.starts,
                                                self.case.goals)
        # The time limit comes with the reference (given, or solved in _solve_reference).
        self.book = EpisodeBook(self.case.starts, goals, 0, self._advance,
                                int(cfg["keep_rejections"]),
                                int(cfg["max_requests_per_peer"]),
                                run_to_limit=self.tracker is not None or self.serve)
        self._new_goals()
        self.navigation = None

    def _lifelong_tasks(self):
        """Return the :class:`GoalTracker` of a lifelong episode (``None``: one-shot)."""
        cfg = self.cfg
        if not cfg["lifelong"]:
            if cfg["tasks_file"]:
                raise NodeExit(EXIT_BAD_INPUT, "tasks_file is for lifelong:=true")
            return None
        if cfg["time_limit"] <= 0:
            raise NodeExit(EXIT_BAD_INPUT, "lifelong:=true needs time_limit:=N > 0 (the "
                           "horizon: a lifelong episode has no end)")
        if cfg["tasks_file"]:
            try:
                tasks = read_task_file(cfg["tasks_file"], self.case.gmap, self.case.starts)
            except TaskError as err:
                raise NodeExit(EXIT_BAD_INPUT, f"bad tasks_file: {err}")
        else:
            tasks = task_stream(self.case.gmap, self.case.starts, self.case.goals,
                                int(cfg["task_seed"]))
        return GoalTracker(tasks)

    def _new_goals(self) -> None:
        """Lifelong: tick off the goals reached at this step, hand out the next ones."""
        if self.tracker is None:
            return
        book = self.book
        for i, goal in self.tracker.arrivals(book.positions, book.step):
            book.goals[i] = goal
            self.arbiter.set_goal(i, goal, book.positions[i])

    def _give_goal(self, robot: int, goal) -> None:
        """Serve mode: robot ``robot``'s goal from now on (called between steps)."""
        self.book.goals[robot] = (int(goal[0]), int(goal[1]))
        self.arbiter.set_goal(robot, goal, self.book.positions[robot])

    def _open_endpoints(self) -> None:
        """Create the publishers, subscriptions and timers of the episode."""
        cfg = self.cfg
        n = self.case.num_agents
        qos = protocol.step_qos(int(cfg["qos_depth"]))
        self.deadline_s = float(cfg["step_deadline_s"])
        self.map_pub = self.create_publisher(OccupancyGrid, protocol.MAP_TOPIC,
                                             protocol.latched_qos())
        self.status_pub = self.create_publisher(EpisodeStatus, protocol.STATUS_TOPIC,
                                                protocol.latched_qos())
        # Other grid_sims' statuses (latched: each one's last) tell of a second episode.
        self.create_subscription(EpisodeStatus, protocol.STATUS_TOPIC, self._on_status,
                                 protocol.latched_qos(8))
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
        # One-shot deadlines (reset when a step begins, cancelled when it ends): the
        # step deadline and the shorter one of the final report round.
        self._deadline_timer = self.create_timer(self.deadline_s, self._on_deadline,
                                                 autostart=False)
        self._report_timer = self.create_timer(float(cfg["final_report_timeout_s"]),
                                               self._on_deadline, autostart=False)
        self._scan_timer = self.create_timer(float(cfg["graph_scan_period_s"]),
                                             self._scan_graph)
        self.negotiated = None if self.arbitration != NEGOTIATED else NegotiatedWorld(
            self, self.case.gmap, self.shielding.vertex_tie, self.shielding.swap)
        if self.serve:
            from .navigate import NavigateServers  # noqa: PLC0415

            self.navigation = NavigateServers(self, self.book, self.case.gmap,
                                              self.distances, self._give_goal)

    def _solve_reference(self) -> None:
        """Find the time limit (the worker thread): given, or from the expert's makespan.

        The shield's distance fields (one per goal) are made here too, before step 0.
        """
        try:
            for goal in self.case.goals:
                self.distances.field(goal)
            if self.cfg["time_limit"] > 0:
                self.book.time_limit, self.limit_source = int(self.cfg["time_limit"]), "given"
                return
            if self.serve:  # runs until stopped
                self.book.time_limit, self.limit_source = SERVE_FOREVER, "serve"
                return
            limits = self.sim.expert.within(float(self.cfg["expert_time_limit_s"]))
            self.expert = expert_reference(self.case, limits, self.distances)
            limit, self.limit_source = episode_time_limit(self.case, self.expert,
                                                          self.distances, self.sim.time_limit)
            self.book.time_limit = int(limit)
        except Exception as err:  # noqa: BLE001 - raised again on the node's thread
            self._reference_error = err

    # -- world -----------------------------------------------------------------

    def _advance(self, positions, actions, preferences):
        if self.negotiated is not None:
            return self.negotiated.advance(self.book.step, positions, actions,
                                           [p is not None for p in preferences])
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
        msg = EpisodeStatus(
            episode_id=self.episode_id, case_digest=self.case_digest,
            map_digest=self.map_digest, started_s=self.started_s,
            fov_height=self.fov[0], fov_width=self.fov[1], arbitration=self.arbitration,
            swap=self.shielding.swap, hindrance=self.shielding.hindrance, state=state,
            step=self.book.step,
            time_limit=self.book.time_limit, num_agents=self.book.num_robots,
            agents_at_goal=sum(self.book.at_goal()), message=message)
        protocol.sign_message(msg, "status", self.key)
        self.status_pub.publish(msg)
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

    def _connected(self, i: int) -> bool:
        """Whether robot ``i``'s own agent node is matched on its action and sense topics.

        Matched endpoints of any other node (someone listening to or writing on the
        robot's topics) do not count: step 0 waits for ``/robot_<i>/agent`` itself,
        and for every endpoint the graph lists to be matched by DDS too.
        """
        action, sense = self.action_subs[i], self.sense_pubs[i]
        if action.get_publisher_count() == 0 or sense.get_subscription_count() == 0:
            return False
        ns = protocol.robot_namespace(i)
        writers = self.get_publishers_info_by_topic(protocol.action_topic(i))
        readers = self.get_subscriptions_info_by_topic(protocol.sense_topic(i))

        def own(endpoints):
            return any(e.node_namespace == ns and e.node_name == "agent" for e in endpoints)

        return own(writers) and own(readers) and action.get_publisher_count() >= \
            len(writers) and sense.get_subscription_count() >= len(readers)

    def _missing(self) -> List[int]:
        return [i for i in range(self.book.num_robots) if not self._connected(i)]

    def _reference_ready(self) -> bool:
        """Whether the time limit is known; logs it and opens the wait for the robots."""
        if self._state != "preparing":
            return True
        if self._reference.is_alive():
            return False
        if self._reference_error is not None:
            raise self._reference_error
        self._init_s = time.perf_counter() - self.began
        self._state = "startup"
        self.get_logger().info(f"time limit {self.book.time_limit} ({self.limit_source}) "
                               f"after {self._init_s:.1f} s: waiting for the robots")
        self._publish_status(EpisodeStatus.STATE_WAITING, "waiting for robots")
        return True

    def _check_startup(self) -> None:
        if self._state == "done" or not self._reference_ready():
            return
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
        if self.navigation is not None and not book.final_round:
            self.navigation.between_steps(book.step)
        if not book.final_round:
            self._publish_status(EpisodeStatus.STATE_RUNNING, f"step {book.step}")
        from gatgs_ros.policy.observation import visible_neighbours

        seen = visible_neighbours(book.positions, self.fov)
        windows = self.windows(*zip(*book.positions)) if book.num_robots else []
        timer, deadline = (self._report_timer, float(self.cfg["final_report_timeout_s"])) \
            if book.final_round else (self._deadline_timer, self.deadline_s)
        parked = self.negotiated.parked(book.positions, book.goals) if self.negotiated else []
        for i, pub in enumerate(self.sense_pubs):
            msg = RobotSense(episode_id=self.episode_id)
            protocol.fill_sense(msg, book.step, i, book.positions[i], book.goals[i],
                                windows[i], seen[i], deadline, book.final_round, parked)
            protocol.sign_message(msg, "sense", self.key)
            pub.publish(msg)
        book.count("sense", book.num_robots)
        timer.reset()
        self._busy = time.perf_counter() - self._step_began

    def _refusal(self, msg: RobotAction, summary: dict) -> Optional[str]:
        """Return why this node refuses an action before the book sees it, or ``None``."""
        problem = None if self.key is None else self.key.check("action", msg, msg.signature)
        if problem is not None:
            return problem
        if summary["episode_id"] != self.episode_id:
            return "other_episode"
        if self._state in ("preparing", "startup"):
            return "not_started"
        return None

    def _on_action(self, msg: RobotAction, topic_robot: Optional[int]) -> None:
        summary = protocol.action_summary(msg)
        robot = self.book.robots[topic_robot] if topic_robot is not None \
            and topic_robot < self.book.num_robots else None
        rejoins = len(robot.rejoins) if robot is not None else 0
        refused = self._refusal(msg, summary)
        if refused is not None:
            ok, reason = self.book.refuse(refused, summary, topic_robot)
        else:
            ok, reason = self.book.offer(summary, topic_robot)
        if not ok:
            self._log_rejection(reason, summary, topic_robot)
        if robot is not None and len(robot.rejoins) > rejoins:
            self.get_logger().info(f"robot {topic_robot} rejoined at step {self.book.step} "
                                   f"(instance {robot.owner})")
        if self._state == "running" and self.book.all_reported():
            self._end_step(timed_out=False)

    def _log_rejection(self, reason: str, summary: dict, topic_robot) -> None:
        seen = self._logged.get(reason, 0) + 1
        self._logged[reason] = seen
        if seen <= int(self.cfg["log_rejections"]) or seen % int(self.cfg["log_every"]) == 0:
            where = "a topic of no robot in the case" if topic_robot is None \
                else protocol.action_topic(topic_robot)
            self.get_logger().warning(
                f"rejected ({reason}, #{seen}): action of robot {summary['robot_id']} for "
                f"step {summary['step']} of episode {summary['episode_id']!r:.40} on {where} "
                f"from instance {summary['instance_id']!r:.40} (sim step {self.book.step})")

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
        self._new_goals()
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
        if self._state == "done":  # stopped for another episode while pausing
            return
        self._state = "running"
        self._begin_step()

    # -- the end ---------------------------------------------------------------

    def _write_result(self) -> None:
        if self.serve:
            self._finish(EpisodeStatus.STATE_SUCCESS, f"served {self.book.time_limit} steps")
            return
        if self.tracker is not None:  # a lifelong episode ends well at its horizon
            goals = sum(len(r) for r in self.tracker.reached)
            self._finish(EpisodeStatus.STATE_SUCCESS, horizon_message(goals, self.book.time_limit))
            return
        success = self.book.success()
        state = EpisodeStatus.STATE_SUCCESS if success else EpisodeStatus.STATE_FAILED
        self._finish(state, end_message(success, self.book.time_limit))

    def on_interrupt(self) -> None:
        """Save what the episode got to when a signal stops it mid-way (exit code 1).

        Stopped before step 0 (still waiting for robots) it exits 0 and writes nothing.
        """
        if self._state not in ("done", "startup", "preparing"):
            if self.serve:  # the way a serving fleet ends
                self._finish(EpisodeStatus.STATE_SUCCESS, f"stopped at step {self.book.step}",
                             publish=False)
                return
            self._finish(EpisodeStatus.STATE_FAILED, f"interrupted at step {self.book.step}",
                         publish=False)

    def _finish(self, state: int, message: str, startup_missing=None,
                publish: bool = True) -> None:
        self._state = "done"
        if self.navigation is not None:
            self.navigation.stop(self.book.step)
        self.exit_code = EXIT_OK if state == EpisodeStatus.STATE_SUCCESS else EXIT_FAILED
        success = state == EpisodeStatus.STATE_SUCCESS
        if self.tracker is not None:  # as in-process: every goal of a task file reached
            success = self.tracker.finished
        self.result = episode_result(self, success, message, startup_missing)
        path = self.cfg["result_file"]
        if path:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                Path(path).write_text(self.result.to_json(indent=1) + "\n")
            except OSError as err:
                self.get_logger().error(f"cannot write the result file {path}: "
                                        f"{err.strerror or err}")
                path = ""
        r, books = self.result, self.result.runtime
        self.get_logger().info(
            f"episode {'SUCCESS' if r.success else 'FAILED'} ({message}): "
            f"{r.steps} steps, makespan {r.makespan}, flowtime {r.flowtime}, "
            f"comm {r.comm_frequency}, rejected {sum(books['rejected']['by_reason'].values())}, "
            f"lost {[x['robot'] for x in books['lost_robots']]}, "
            f"{books['wall']['steps_per_s'] or 0:.1f} steps/s"
            + (f"; result in {path}" if path else ""))
        if not publish:
            return
        self._publish_status(state, message)
        self._linger(self._no_robot_connected)

    def _linger(self, settled) -> None:
        """Stop once ``settled()`` holds (polled each ``graph_poll_s``) or the linger is over."""
        self._finished_at = time.perf_counter()

        def poll():
            waited = time.perf_counter() - self._finished_at
            if waited > float(self.cfg["shutdown_linger_s"]) or settled():
                self._linger_timer.cancel()
                self.stop_requested = True
        self._linger_timer = self.create_timer(float(self.cfg["graph_poll_s"]), poll)

    def _no_robot_connected(self) -> bool:
        """Whether no agent listens any more (they have seen the final status)."""
        return not any(p.get_subscription_count() > 0 for p in self.sense_pubs)


def main(args=None) -> int:
    """Entry point of ``ros2 run gatgs_ros grid_sim``."""
    return run_node(GridSimNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
