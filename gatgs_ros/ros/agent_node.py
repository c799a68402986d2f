"""The ``agent`` executable: one robot's node (``agent`` in ``/robot_<id>``), or several.

A robot knows the static map (``/map``, once), its own goal, and each step what
its sensor reports on ``/robot_<id>/sense``.  It drives
:class:`gatgs_ros.policy.api.AgentBrain` exactly as the in-process
:class:`~gatgs_ros.policy.api.Planner` does: ``think`` (observation, embedding,
selection of ``S_i``), the features of ``S_i`` over the ``get_features``
services, ``decide``, then ``preferences(step, rule)``: the action goes out with
the robot's full order of the five actions (what grid_sim's ``pibt`` shield
uses; the rule is ``config/sim.yaml``'s ``shielding`` section, overridden by the
parameters ``preferences``, ``temperature``, ``preference_seed`` and
``distance_weight``).  Embeddings travel in the service reply, so only requested
embeddings cross the wire: every reply is one transfer ``j -> i`` of the paper's
count, and wire traffic equals the counted traffic.

Nothing here blocks the executor: the sense callback starts a task that awaits
the replies, and the service's answer is a task that awaits this robot's own
embedding of the requested step (a future resolved when that step's sense
arrives) or refuses a past step (:mod:`.node_runtime` says why tasks).
``robot_ids`` hosts several robots on one executor in one process; their thinks
(observation, embedding, selection) of a step run as one batch
(:meth:`~.process_shared.ProcessShared.think`).  Its helpers: the process's shared
clients and batches (:mod:`.process_shared`), the timeout alarms (:mod:`.alarms`) and
the request side of the exchange (:mod:`.feature_requests`, with the vetted
service call of :mod:`.vetted_call`); what the process resolves before its
nodes exist (parameters, robot ids, goals, model): :mod:`.agent_settings`.

**What a robot believes.**  It binds to one episode: the one named by its
``episode_id`` parameter, else the first running episode on the domain whose case
digest is its own case's (:func:`gatgs_ros.ros.protocol.case_digest`), and takes
only that episode's map (by digest), senses, feature requests and replies.  Every
message is checked at the boundary (:mod:`gatgs_ros.ros.protocol`); with a fleet key
(``fleet_key_file``) every one must also carry a good signature, and the robot signs
what it sends.  A rejected message is counted by reason (the total goes out with
each action) and otherwise ignored.  The robot acts on the next step at once and on
a jump ahead only once the step after it confirms it (:class:`~.protocol.StepGate`).
Its obstacle channel is the FOV window of its own sensor message.

``variant:=pibt`` runs the baseline (:class:`gatgs_ros.policy.baseline.RuleBrain`, no
model): the order of its goal-distance field, no features asked for or served.
"""

from __future__ import annotations

import sys
import time
import uuid
from collections import Counter
from typing import Dict, List, Optional, Tuple

import numpy as np
from gatgs_msgs.msg import Embedding, EpisodeStatus, RobotAction, RobotSense
from gatgs_msgs.srv import GetFeatures
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.task import Future

from gatgs_ros.config import load_node_config
from gatgs_ros.core.arbiter import BASELINE, NEGOTIATED
from gatgs_ros.core.grid import STAY
from gatgs_ros.core.preferences import PreferenceRule
from gatgs_ros.policy.switching import EXPERT
from gatgs_ros.policy.variants import GRAPH_FILTER

from . import protocol
from .agent_settings import (
    LIST_TYPES, TOPIC, preference_rule, read_settings, resolve_model, robot_goals, robot_ids,
)
from .node_runtime import (
    EXIT_BAD_INPUT, EXIT_OK, NodeExit, as_task, create_deferred_service, run_nodes,
)
from .params import UnknownParameterError, check_overrides, declare_config
from .alarms import Alarms
from .feature_requests import FeatureRequests
from .process_shared import ProcessShared, footprint
from .sensor_window import SensorWindow

TERMINAL = protocol.TERMINAL_STATES
# The share of the step deadline a robot negotiates at most: it still reports in time.
NEGOTIATE_SHARE = 0.8
# Rejections logged in full per reason, then every LOG_EVERY-th; maps kept by digest;
# senses kept while the robot waits for its episode and map.
LOG_REJECTIONS, LOG_EVERY, KEEP_MAPS, KEEP_PENDING = 3, 100, 4, 8


class RobotAgent(FeatureRequests, Node):
    """One robot: senses, thinks, exchanges features, decides (see the module doc)."""

    def __init__(self, robot_id: int, settings: dict, policy, goal: Optional[tuple],
                 shared: Optional[ProcessShared] = None,
                 rule: Optional[PreferenceRule] = None,
                 key: Optional[protocol.FleetKey] = None,
                 case_digest: Optional[str] = None):
        super().__init__("agent", namespace=protocol.robot_namespace(robot_id),
                         start_parameter_services=bool(settings["parameter_services"]),
                         parameter_overrides=protocol.lean_node_overrides())
        try:  # a params file may target this node (/robot_<id>/agent) alone
            check_overrides(self, settings, "agent", protocol.LEAN_NODE_OVERRIDE_NAMES)
        except UnknownParameterError as err:
            raise NodeExit(EXIT_BAD_INPUT, str(err))
        if settings["parameter_services"]:  # only visible (and worth the events) then
            declare_config(self, load_node_config("agent"), LIST_TYPES)
        self.robot_id = int(robot_id)
        self.settings = settings
        self.policy = policy
        self.goal = goal
        self.rule = rule if rule is not None else preference_rule(settings)
        self.key = key
        self.case_digest = case_digest
        self.wanted_episode = str(settings["episode_id"])
        self.instance_id = uuid.uuid4().hex[:12]
        self.exit_code = EXIT_OK
        self.stop_requested = False
        self.executor_kind = str(settings["executor"])
        self.timeout_s = float(settings["feature_timeout_s"])
        self.retry_s = float(settings["feature_retry_s"])
        self.first_retry_s = min(float(settings["feature_first_retry_s"]), self.retry_s)
        self.poll_s = float(settings["service_poll_s"])
        self.preconnect = str(settings["preconnect"])
        self.brain = None
        self.peer = None  # its side of the negotiation, under negotiated arbitration
        self.fov: Optional[Tuple[int, int]] = None  # the sensor's, once bound
        self.step = -1
        self.gate = protocol.StepGate()
        self.episode: Optional[str] = None      # the bound episode id
        self.episode_status: Optional[EpisodeStatus] = None
        self.num_agents: Optional[int] = None
        self.rejected: Counter = Counter()
        self._held_logged = False
        self._sim_matched = False
        self._maps: Dict[str, np.ndarray] = {}                # digest -> grid
        self._sensor = SensorWindow()
        # Senses that came before the episode and its map: the last KEEP_PENDING, replayed
        # in step order (one latest sense would let a made-up future one hide the real).
        self._pending_senses: List[RobotSense] = []
        self._values: Dict[Tuple[int, int], list] = {}      # (step, round) -> features
        self._waiters: Dict[Tuple[int, int], List[Future]] = {}
        self._served: Dict[int, List[int]] = {}             # step -> requesters served
        self._served_keys = set()                           # (step, round, requester)
        self.shared = shared if shared is not None else ProcessShared()
        # Reentrant: a coroutine suspended in one callback (a step awaiting its replies,
        # a service call awaiting this robot's embedding) must not lock the node's
        # other callbacks out, or two robots waiting on each other deadlock.
        self.group = self.shared.group
        qos = protocol.step_qos(int(settings["qos_depth"]))
        # Made once the robot can act (_maybe_start): grid_sim starts step 0 when it
        # sees every robot's action publisher, so a robot still binding, making its
        # feature clients or building its brain does not hold step 0 up.
        self._action_qos = qos
        self._action_pub = None
        self.create_subscription(RobotSense, "sense", as_task(self, self._on_sense), qos,
                                 callback_group=self.group, event_callbacks=protocol.lean_sub())
        self.create_subscription(OccupancyGrid, protocol.MAP_TOPIC, self._on_map,
                                 protocol.latched_qos(KEEP_MAPS), callback_group=self.group,
                                 event_callbacks=protocol.lean_sub())
        create_deferred_service(self, GetFeatures, "get_features", self._serve,
                                callback_group=self.group)
        # embedding_transport:=topic: asked-for values go out on /robot_<id>/embedding
        self.transport = str(settings["embedding_transport"])
        self.embedding_depth = int(settings["qos_depth"])
        self.embedding_pub = None
        self._published = set()                              # (step, round) sent
        if self.transport == TOPIC:
            self.embedding_pub = self.create_publisher(
                Embedding, "embedding", protocol.latched_qos(self.embedding_depth),
                event_callbacks=protocol.lean_pub())
        self.shared.adopt(self, self.timeout_s, self.first_retry_s, self.poll_s)
        self._timeouts, self._polls = self.shared.timeouts, self.shared.polls
        deciding = (f"variant {BASELINE}, the rule: no model, no features" if policy is None
                    else f"variant {policy.variant.name}, "
                    f"{'torch-free' if policy.net is None else 'torch'} inference")
        self.get_logger().info(
            f"agent robot_id={self.robot_id} started ({deciding}, "
            f"goal {goal}, preferences {self.rule.kind} T={self.rule.temperature} "
            f"seed {self.rule.seed} w={self.rule.distance_weight}, "
            f"embeddings by {self.transport}, fleet key {'on' if key is not None else 'off'}, "
            f"episode "
            f"{self.wanted_episode or 'the first of its case'}, instance {self.instance_id})")

    # -- lifecycle -----------------------------------------------------------

    def _fatal(self, message: str) -> None:
        self.get_logger().fatal(message)
        self.exit_code = EXIT_BAD_INPUT
        self.stop_requested = True

    def _reject(self, reason: str, what: str) -> None:
        """Count a message this robot does not believe (``what`` says which) and log it."""
        self.rejected[reason] += 1
        seen = self.rejected[reason]
        if seen <= LOG_REJECTIONS or seen % LOG_EVERY == 0:
            self.get_logger().warning(f"rejected ({reason}, #{seen}): {what} "
                                      f"(robot at step {self.step})")

    def _signature_problem(self, kind: str, msg) -> Optional[str]:
        return None if self.key is None else self.key.check(kind, msg, msg.signature)

    def embedding_problem(self, msg) -> Optional[str]:
        """Return why a sample on a peer's embedding topic is not believed (``None``: it is)."""
        problem = self._signature_problem("embedding", msg)
        if problem is None and msg.episode_id != self.episode:
            problem = "other_episode"
        return problem

    def _binds(self, msg: EpisodeStatus) -> bool:
        """Whether an unbound robot takes this (checked) status's episode as its own."""
        if self.wanted_episode:
            return msg.episode_id == self.wanted_episode
        return self.case_digest is None or msg.case_digest == self.case_digest

    def on_status(self, msg: EpisodeStatus) -> None:
        """Take an ``/episode_status`` (the process's subscription hands each one over)."""
        problem = self._signature_problem("status", msg) or protocol.check_status(msg)
        if problem is not None:
            self._reject(problem, f"episode status of episode {msg.episode_id!r:.80}")
            return
        if self.episode is None:
            if not self._binds(msg):
                self._reject("other_episode", f"status of episode {msg.episode_id} "
                             "(not this robot's case)")
                return
            if msg.state in TERMINAL:
                if self.settings["exit_on_episode_end"]:
                    self.get_logger().info(f"episode {msg.episode_id} of this case is "
                                           f"already over: {msg.message}")
                    self.stop_requested = True
                return
            self._bind(msg)
            return
        bound = self.episode_status
        if (msg.episode_id, msg.started_s) != (bound.episode_id, bound.started_s):
            self._reject("other_episode", f"status of episode {msg.episode_id} "
                         f"(bound to {self.episode})")
            return
        self.episode_status = msg
        self._witness(msg.step)
        if msg.state in TERMINAL and self.settings["exit_on_episode_end"]:
            self.get_logger().info(f"episode over at step {msg.step}: {msg.message} "
                                   f"(process: {footprint()})")
            self.stop_requested = True

    def _bind(self, msg: EpisodeStatus) -> None:
        if msg.num_agents and self.robot_id >= msg.num_agents:
            self._fatal(f"robot id {self.robot_id} is not in the case "
                        f"({msg.num_agents} robots: 0..{msg.num_agents - 1})")
            return
        fov = (int(msg.fov_height), int(msg.fov_width))
        if self.policy is not None and fov != tuple(self.policy.variant.fov):
            self._fatal(f"the sensor FOV {fov[0]}x{fov[1]} does not match the model's "
                        "{}x{}".format(*self.policy.variant.fov))
            return
        self.fov = fov
        self.episode, self.episode_status = msg.episode_id, msg
        self.num_agents = int(msg.num_agents)
        self.get_logger().info(f"bound to episode {self.episode} ({msg.num_agents} robots)")
        if self.preconnect == "all" and self.policy is not None:  # discovery before step 0
            for j in range(self.num_agents):
                if j != self.robot_id:
                    self._client(j)
        self._maybe_start()
        self._witness(msg.step)

    def _witness(self, step: int) -> None:
        """Tell the gate the step the episode's status announces; act on a held sense due."""
        due = self.gate.witness(step)
        if due is not None and self.brain is not None:
            self.executor.create_task(self._on_sense, due)

    def _on_map(self, msg: OccupancyGrid) -> None:
        if self.brain is not None:
            return
        try:
            grid = protocol.occupancy_to_grid(msg)
        except ValueError as err:
            self._reject("bad_map", str(err))
            return
        digest = protocol.map_digest(grid)
        self._maps[digest] = grid
        while len(self._maps) > KEEP_MAPS:
            del self._maps[next(iter(self._maps))]
        self._maybe_start()

    def _maybe_start(self) -> None:
        """Build the brain once bound and the episode's map is here; take a held sense."""
        from gatgs_ros.core.grid import GridMap
        from gatgs_ros.policy.api import AgentBrain
        from gatgs_ros.policy.baseline import RuleBrain

        if self.brain is not None or self.episode is None:
            return
        grid = self._maps.get(self.episode_status.map_digest)
        if grid is None:
            return
        self._maps.clear()
        gmap = GridMap(grid)
        if self.goal is None or not gmap.is_free(self.goal):
            self._fatal(f"goal {self.goal} of robot {self.robot_id} is not a free cell of "
                        f"the {gmap.height}x{gmap.width} map")
            return
        if self.policy is None:
            self.brain = RuleBrain(gmap, self.goal, self.robot_id)
        else:
            self.brain = AgentBrain(self.policy, gmap, self.goal, self.robot_id,
                                    windows=self._sensor)
            self.brain.distances.field(self.goal)  # the goal's distance field, before step 0
        if self.episode_status.arbitration == NEGOTIATED:
            self.peer = self.shared.negotiation_peer(self, gmap, self.brain.distances)
        self.shared.announce_when_connected(self, self.timeout_s)

    def announce(self) -> None:
        """Ready to act: make the action publisher (what grid_sim waits for), take held senses."""
        self._action_pub = self.create_publisher(RobotAction, "action", self._action_qos,
                                                 event_callbacks=protocol.lean_pub())
        pending, self._pending_senses = self._pending_senses, []
        for msg in sorted(pending, key=lambda m: int(m.step)):
            self.executor.create_task(self._on_sense, msg)

    # -- the step --------------------------------------------------------------

    def _sense_problem(self, msg: RobotSense) -> Optional[str]:
        """Return why this (bound, mapped) robot rejects a sense, or ``None``."""
        if msg.episode_id != self.episode:
            return "other_episode"
        problem = protocol.check_sense(msg, self.robot_id, self.fov,
                                       self.brain.gmap.grid.shape, self.num_agents)
        if problem is None and not self.brain.gmap.is_free((msg.goal_row, msg.goal_col)):
            return "bad_goal"
        return problem

    async def _on_sense(self, msg: RobotSense) -> None:
        began = time.perf_counter()
        step = int(msg.step)
        problem = self._signature_problem("sense", msg)
        if problem is None and self.episode is not None and msg.episode_id != self.episode:
            problem = "other_episode"
        if problem is not None:
            self._reject(problem, f"sense for step {step} of episode {msg.episode_id!r:.80}")
            return
        if self._action_pub is None:  # not ready (_maybe_start, announce)
            if not self._pending_senses:
                self.get_logger().info(f"sense for step {step} before this robot's episode, "
                                       "map and feature clients: waiting for them")
            self._pending_senses = (self._pending_senses + [msg])[-KEEP_PENDING:]
            return
        problem = self._sense_problem(msg)
        if problem is not None:
            self._reject(problem, f"sense for step {step}")
            return
        if msg.final:
            if step != self.gate.last + 1:
                self._reject("stale_step" if step <= self.gate.last else "future_step",
                             f"final report round at step {step}")
                return
            await self._publish(step, STAY, (), RobotAction.MODE_LEARNED, [], 0, 0, 0, began,
                                float(msg.deadline_s))
            return
        verdict = self.gate.admit(step, msg)
        if verdict == "stale":
            return
        if verdict == "held":
            if not self._held_logged:
                self._held_logged = True
                self.get_logger().info(f"sense for step {step}, ahead of step "
                                       f"{self.gate.last + 1}: acting on it once the "
                                       "episode's status says the simulator is there")
            return
        self.gate.enter(step)
        self._enter_step(step)
        brain = self.brain
        goal = (int(msg.goal_row), int(msg.goal_col))
        if goal != brain.goal:  # a lifelong episode's next task
            brain.set_goal(goal)
        if self.policy is None:  # the pibt baseline: its rule, nothing exchanged
            order = brain.preferences((int(msg.row), int(msg.col)), step, self.rule.seed)
            action = await self._arbitrate(step, msg, order, order[0])
            if self.step == step:
                await self._publish(step, action, order, RobotAction.MODE_RULE, [], 0, 0, 0,
                                    began, float(msg.deadline_s))
            return
        neighbours = protocol.sense_neighbours(msg)
        self._sensor.update((msg.row, msg.col), protocol.sense_window(msg))
        requests, action = await self.shared.think(brain, (msg.row, msg.col), neighbours,
                                                   step)
        if self.step != step:  # superseded while the batch waited
            return
        self._offer((step, 0), brain.feature_array)
        width = len(self._values[(step, 0)])
        # The GNN baseline relays: every agent takes part in every round.
        relays = brain.variant.aggregator == GRAPH_FILTER
        received, sent, failed, timed_out = [], 0, 0, 0
        for round_ in range(brain.rounds):
            replies = {}
            if requests:
                replies, n_sent, n_failed, n_timed_out = \
                    await self._exchange(step, round_, requests, width)
                if self.step != step:  # superseded: the simulator moved on without us
                    return
                sent, failed, timed_out = sent + n_sent, failed + n_failed, \
                    timed_out + n_timed_out
                if len(replies) < len(requests):
                    # Decide without the missing ones (the API takes one reply per request).
                    requests = brain.drop_unanswered(replies)
                received.extend(requests)
            if requests or relays:
                brain.receive(round_, replies)
            if round_ + 1 < brain.rounds:
                self._offer((step, round_ + 1), brain.message(round_ + 1))
        if action is None:  # not decided in the think batch: it asked, or relays
            action = await self.shared.decide(brain)
            if self.step != step:  # superseded while the batch waited
                return
        order = brain.preferences(step, self.rule)
        mode = RobotAction.MODE_EXPERT if brain.mode == EXPERT else RobotAction.MODE_LEARNED
        action = await self._arbitrate(step, msg, order, action)
        if self.step != step:  # superseded while it negotiated
            return
        await self._publish(step, action, order, mode, received, sent, failed, timed_out,
                            began, float(msg.deadline_s))
        if self.preconnect == "visible":
            # After the action is out: creating a client costs milliseconds.
            for j, _, _ in neighbours:
                self._client(j)

    async def _arbitrate(self, step: int, msg: RobotSense, order, action: int) -> int:
        """Under negotiated arbitration the move won from the neighbours, else ``action``."""
        if self.peer is None:
            return action
        seen = {(msg.row + dr, msg.col + dc): j for j, dr, dc in protocol.sense_neighbours(msg)}
        status = self.episode_status
        move, _ = await self.peer.negotiate(
            step, (int(msg.row), int(msg.col)), (int(msg.goal_row), int(msg.goal_col)), seen,
            list(zip(msg.parked_rows, msg.parked_cols)), order, status.swap, status.hindrance,
            NEGOTIATE_SHARE * float(msg.deadline_s))
        return move

    def _enter_step(self, step: int) -> None:
        """Make ``step`` current: past values and waiters go, late waiters are refused."""
        self.step = step
        for key in [k for k in self._values if k[0] < step]:
            del self._values[key]
        for key in [k for k in self._waiters if k[0] < step]:
            for fut in self._waiters.pop(key):
                self._resolve(fut, None)
        for old in [s for s in self._served if s < step - 1]:
            del self._served[old]
        self._served_keys = {k for k in self._served_keys if k[0] >= step - 1}
        self._published = {k for k in self._published if k[0] >= step - 1}

    async def _publish(self, step, action, preferences, mode, received, sent, failed,
                       timed_out, began, deadline_s: float) -> None:
        """Publish the action once grid_sim's subscription is matched on our side.

        grid_sim starts when *it* sees every robot's action publisher, which does not
        mean the publisher has discovered grid_sim's subscription yet; a reliable,
        volatile message published before that would be lost.  So wait for the match
        (polling, at most until the step's deadline) before the first publish: the
        graph lists a subscription of ``/grid_sim`` and the publisher has matched as
        many subscriptions as the graph lists (another node listening in does not
        count for grid_sim's).
        """
        give_up = time.monotonic() + deadline_s
        while not self._sim_matched and time.monotonic() < give_up:
            readers = self.get_subscriptions_info_by_topic(self._action_pub.topic_name)
            self._sim_matched = any(r.node_name == "grid_sim" for r in readers) and \
                self._action_pub.get_subscription_count() >= len(readers)
            if not self._sim_matched:
                await self.poll_wait()
        msg = RobotAction(episode_id=self.episode, step=step, robot_id=self.robot_id,
                          action=int(action), preferences=[int(a) for a in preferences],
                          mode=mode, received_from=[int(j) for j in received],
                          requests_sent=sent, requests_failed=failed,
                          requests_timed_out=timed_out,
                          served_to=self._served.pop(step - 1, []),
                          decide_s=time.perf_counter() - began, instance_id=self.instance_id,
                          rejected=min(sum(self.rejected.values()), 2 ** 32 - 1))
        protocol.sign_message(msg, "action", self.key)
        self._action_pub.publish(msg)

    # -- requesting ------------------------------------------------------------

    def _client(self, peer: int):
        return self.shared.client(peer)

    # -- serving ---------------------------------------------------------------

    def _resolve(self, fut: Future, value) -> None:
        if not fut.done():
            fut.set_result(value)
            self.shared.nudge()

    def _offer(self, key: Tuple[int, int], value) -> None:
        # Exact float32 values (the engine's grid); tensors and arrays alike.
        values = np.asarray(value, dtype=np.float32).ravel().tolist()
        self._values[key] = values
        for fut in self._waiters.pop(key, []):
            self._resolve(fut, values)

    def _request_problem(self, request) -> Optional[str]:
        problem = self._signature_problem("request", request)
        if problem is None and self.episode is not None \
                and request.episode_id != self.episode:
            problem = "other_episode"
        return problem or protocol.check_request(request, self.robot_id,
                                                 self.policy.variant.rounds, self.num_agents)

    def _refuse(self, response, why: str):
        response.ok = False
        response.message = why
        protocol.sign_message(response, "reply", self.key)
        return response

    async def _serve(self, request, response):
        step, round_ = int(request.step), int(request.exchange_round)
        response.step = step
        response.robot_id = self.robot_id
        response.requester_id = int(request.requester_id)
        response.exchange_round = round_
        response.episode_id = self.episode or ""
        problem = self._request_problem(request)
        if problem is not None:
            self._reject(problem, f"feature request of robot {request.requester_id} for "
                         f"step {step} round {round_}")
            return self._refuse(response, f"refused: {problem}")
        if self.brain is not None and step > self.step + 1:
            return self._refuse(response, f"step {step} is ahead of robot {self.robot_id} "
                                f"(at step {self.step})")
        key = (step, round_)
        value = self._values.get(key)
        # Not there yet (the map or this step's sense has not arrived, this step's
        # think or a later round is under way): wait for it.  A past step is refused
        # at once.
        if value is None and (self.brain is None or step >= self.step):
            fut = Future()
            self._waiters.setdefault(key, []).append(fut)
            alarm = self._timeouts.at(time.monotonic() + self.timeout_s,
                                      lambda: self._resolve(fut, None))
            value = await fut
            Alarms.drop(alarm)
        response.episode_id = self.episode or ""
        if value is None:
            return self._refuse(response, f"no value for step {step} round {round_} "
                                f"(robot {self.robot_id} is at step {self.step})")
        # The robot bound its episode while the request waited: check it again, so a
        # requester it would have refused never ends up in its served_to report.
        problem = self._request_problem(request)
        if problem is not None:
            self._reject(problem, f"feature request of robot {request.requester_id} for "
                         f"step {step} round {round_}")
            return self._refuse(response, f"refused: {problem}")
        response.ok = True
        if self.embedding_pub is None:
            response.features = value
        elif key not in self._published:  # once per step and round, whoever asks
            self._published.add(key)
            embedding = Embedding(episode_id=self.episode, step=step, robot_id=self.robot_id,
                                  exchange_round=round_, features=value)
            protocol.sign_message(embedding, "embedding", self.key)
            self.embedding_pub.publish(embedding)
        protocol.sign_message(response, "reply", self.key)
        requester = int(request.requester_id)
        if (step, round_, requester) not in self._served_keys:  # a retry counts once
            self._served_keys.add((step, round_, requester))
            self._served.setdefault(step, []).append(requester)
        return response


def build_agents() -> List[RobotAgent]:
    """Read the parameters once, load the policy once, make one node per robot."""
    settings = read_settings()
    rule = preference_rule(settings)
    ids = robot_ids(settings)
    try:
        key = protocol.load_fleet_key(settings["fleet_key_file"])
    except protocol.FleetKeyError as err:
        raise NodeExit(EXIT_BAD_INPUT, str(err))
    goals, digest = robot_goals(settings, ids)
    policy = None  # variant:=pibt: the rule, no model
    if settings["variant"] != BASELINE:
        policy, source = resolve_model(settings)
        if source == "untrained":
            print(f"[WARN] robots {ids}: UNTRAINED model (random weights, seed "
                  f"{settings['untrained_seed']}, gain {settings['untrained_gain']})",
                  file=sys.stderr)
        policy.warm_up()  # its first evaluations' one-time costs, before the first step
    elif settings["model"]:
        raise NodeExit(EXIT_BAD_INPUT, f"variant {BASELINE} runs no model: leave model "
                       f"empty, not {settings['model']!r}")
    shared = ProcessShared()
    return [RobotAgent(i, settings, policy, goals[i], shared, rule, key, digest)
            for i in ids]


def main(args=None) -> int:
    """Entry point of ``ros2 run gatgs_ros agent``."""
    return run_nodes(build_agents, args=args)


if __name__ == "__main__":
    sys.exit(main())
