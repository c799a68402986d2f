"""The public step API: drive the policy from any simulator, one step at a time.

Two levels, one implementation:

* :class:`AgentBrain` is **one robot**: it knows the static map, its goal, its
  own cell and the ``(id, dr, dc)`` of the agents in its FOV, and keeps its own
  state (visit counter, mode, cached A* path).  A ROS agent node uses it::

      brain = AgentBrain(policy, gmap, goal, agent_id=3)
      requests = brain.think(position, neighbours)  # obs -> embedding -> selection
      serve(brain.feature)                          # float32-exact, for requesters
      replies = {j: ask(j) for j in requests}       # the features of S_i
      action = brain.decide(replies)                # GAT step + MLP, or the A* switch
      order = brain.preferences(step, rule)         # all five actions, for PIBT

  (The GNN baseline exchanges ``brain.rounds`` times: ``brain.receive(r, msgs)``
  with the neighbours' ``brain.message(r)``, then ``brain.decide()``.)

* :class:`Planner` is **all robots of one case** for an in-process simulator::

      policy = Policy.load("models/gat_gs.pt")      # or Policy.untrained("gat_gs", seed=0)
      planner = Planner(policy, gmap, goals, sim_settings().shielding)
      positions = list(starts)
      for t in range(time_limit):
          if positions == list(goals):
              break
          step = planner.step(positions)            # shielded actions + communication
                                                    # (shield: config/sim.yaml's)
          positions = apply_actions(positions, step.actions)  # core.shielding

  It calls the very same per-agent methods and batches only the network
  evaluations (:class:`~gatgs_ros.policy.exact.ExactEngine` is exact, so a
  batched row equals the single-agent evaluation bit for bit; the tests check
  actions, features and transfers against independent brains).

Per step and agent, in order: the strategy switch updates (``learned`` /
``expert``); the observation is built; a learned agent not at its goal selects
its communication set ``S_i`` (quadrants + counterfactuals for GAT-GS/GAT-S,
every FOV agent for GAT-G, every agent within ``comm_range`` for GNN/MAGAT-B);
features ``j -> i`` are transferred for ``j`` in ``S_i`` (one transfer each,
``rounds`` transfers each for the GNN); the agent decides.  An agent at its
goal outputs STAY, requests nothing and is still seen by, and still serves its
feature to, the others (in the GNN it also relays: it takes part in every
round, requesting from its comm-range neighbours).  An agent in expert mode
requests nothing and follows its static A* path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from gatgs_ros.core.astar import DistanceCache, detour_path, path_along_field
from gatgs_ros.core.grid import STAY, Cell, GridMap
from gatgs_ros.core.arbiter import PIBT, Arbiter, ShieldSettings
from gatgs_ros.core.preferences import (
    PreferenceRule, distance_preferences, logit_preferences, uniforms,
)
from gatgs_ros.settings import as_variant

from .exact_engine import ExactEngine, argmax_actions
from .exact_math import DT, as_float64
from .observation import (
    NUM_CHANNELS, Neighbour, ObstacleWindows, build_observations, fov_shape, goal_projection,
    half_widths, intercepted_path, visible_neighbours,
)
from .selection import (
    counterfactual_observations, quadrant_candidates, request_set, selected_quadrants,
    within_range,
)
from .switching import EXPERT, FOV_DETOUR, LEARNED, StrategySwitch
from .variants import GAT, GRAPH_FILTER, VariantConfig


class Policy:
    """A trained (or untrained) net bound to one variant, ready for inference.

    ``net`` is the torch :class:`~gatgs_ros.policy.model.PolicyNet`, or ``None`` for
    a policy run without torch on its ``engine`` (:meth:`load` of an export).
    """

    def __init__(self, net, variant: Union[str, VariantConfig],
                 engine: Optional[ExactEngine] = None):
        self.variant = as_variant(variant)
        if net is not None and net.architecture != self.variant.architecture():
            raise ValueError(f"the net's architecture does not match variant "
                             f"{self.variant.name!r}")
        if net is None and engine is None:
            raise ValueError("a policy needs a net or an engine")
        self.net = None if net is None else net.eval()
        self.engine = engine or ExactEngine.from_net(self.net, self.variant.exact)
        self.cache_size = int(self.variant.inference.get("embedding_cache", 0))
        self._cache: Dict[bytes, np.ndarray] = {}
        self.cache_hits = self.cache_misses = 0

    @classmethod
    def untrained(cls, variant: Union[str, VariantConfig] = "gat_gs", seed: int = 0,
                  gain: float = 1.0) -> "Policy":
        """Random but reproducible weights, for smoke tests and benchmarks (see ``build_net``)."""
        from .model import build_net  # noqa: PLC0415 (imports torch)

        v = as_variant(variant)
        return cls(build_net(v.architecture(), seed, gain), v)

    @classmethod
    def load(cls, path, variant: Union[str, VariantConfig, None] = None,
             source=None) -> "Policy":
        """Load a checkpoint (a ``.npz`` export: without torch, the same bits).

        ``variant`` defaults to the one it was trained as; ``source``: the ``.pt``
        an export must have been made from (:func:`~.export.load_export`).
        """
        if str(path).endswith(".npz"):
            from .export import load_export  # noqa: PLC0415 (avoid an import cycle)

            spec, meta = load_export(path, variant, source)
            v = as_variant(meta["variant"] if variant is None else variant)
            return cls(None, v, ExactEngine(spec, v.exact))
        from .checkpoint import load_checkpoint  # noqa: PLC0415 (avoid an import cycle)

        net, meta = load_checkpoint(path, variant)
        return cls(net, variant if variant is not None else meta["variant"])

    def warm_up(self, batch_sizes: Sequence[int] = (1, 4, 16, 64)) -> None:
        """Run every model call once on zero inputs of these batch sizes, caching nothing.

        A fresh process pays milliseconds for the first evaluation of each kind
        (numpy's and torch's first calls, MKL's set-up for the batched products); a
        robot does that at start-up rather than in its first step.
        """
        fh, fw = fov_shape(self.variant.fov)
        for n in batch_sizes:
            feats = self.engine.embed(np.zeros((n, NUM_CHANNELS, fh, fw), dtype=DT))
            if self.engine.kind == GAT:
                self.engine.skip_logits(feats)
            if self.engine.kind == GRAPH_FILTER:
                self.engine.graph_filter([feats] * (self.variant.rounds + 1))
            else:
                self.engine.logits(self.engine.aggregate(
                    feats, np.zeros((n, 2, feats.shape[1]), dtype=DT), np.ones((n, 2), bool)))

    # The four model calls of a step, for any batch (one agent or all of them).
    def embed(self, obs) -> np.ndarray:
        """CNN features ``[B, H]`` of observations ``[B, 4, r_h, r_w]``.

        ``uint8`` observations go through a bounded cache keyed by their bytes:
        the engine is exact and batch-invariant, so a feature is a pure function
        of its observation and a cached one is the same bits as a fresh one.
        (Agents that wait, or sit at their goal in a quiet neighbourhood, see
        the same observation step after step.)
        """
        if not (self.cache_size and isinstance(obs, np.ndarray) and obs.dtype == np.uint8):
            return self.engine.embed(obs)
        obs = obs.reshape(-1, *obs.shape[-3:])
        keys = [row.tobytes() for row in obs]
        rows: List[Optional[np.ndarray]] = [self._cache.get(k) for k in keys]
        missing = [i for i, r in enumerate(rows) if r is None]
        self.cache_hits += len(rows) - len(missing)
        self.cache_misses += len(missing)
        if missing:
            fresh = self.engine.embed(obs[missing])
            for i, f in zip(missing, fresh):
                rows[i] = f
                self._cache[keys[i]] = f
            while len(self._cache) > self.cache_size:  # oldest first
                del self._cache[next(iter(self._cache))]
        if not rows:
            return self.engine.embed(obs)
        return np.stack(rows)

    def skip_actions(self, features) -> List[int]:
        """Arg-max actions of the MLP fed the CNN feature directly (the counterfactual test)."""
        return argmax_actions(self.engine.skip_logits(features))

    def aggregate_and_decide(self, own_feature, neighbour_features: Sequence) -> int:
        """One GAT/MAGAT agent: its feature ``[H]`` and those of ``S_i`` (in ``S_i`` order)."""
        return self.aggregate_and_decide_batch([own_feature], [neighbour_features])[0]

    def aggregate_and_decide_batch(self, own_features: Sequence,
                                   neighbour_features: Sequence[Sequence]) -> List[int]:
        """:meth:`aggregate_and_decide` for many agents at once (same bits per agent)."""
        return argmax_actions(self.aggregate_logits_batch(own_features, neighbour_features))

    def aggregate_logits_batch(self, own_features: Sequence,
                               neighbour_features: Sequence[Sequence]) -> np.ndarray:
        """Return the action logits ``[Q, 5]`` behind :meth:`aggregate_and_decide_batch`."""
        own = np.stack([as_float64(f) for f in own_features])
        neigh = _stack_neighbours(neighbour_features, own.shape[1])
        mask = np.zeros(neigh.shape[:2], dtype=bool)
        for q, r in enumerate(neighbour_features):
            mask[q, :len(r)] = True
        return self.engine.logits(self.engine.aggregate(own, neigh, mask))


def _stack_neighbours(rows: Sequence[Sequence], width: int) -> np.ndarray:
    """Pad per-agent neighbour feature lists to ``[Q, M, H]`` (zeros where missing)."""
    m = max((len(r) for r in rows), default=0)
    out = np.zeros((len(rows), m, width), dtype=DT)
    for q, r in enumerate(rows):
        for k, f in enumerate(r):
            out[q, k] = as_float64(f)
    return out


class AgentBrain:
    """One robot's policy state and per-step logic (see the module doc)."""

    def __init__(self, policy: Policy, gmap: GridMap, goal: Cell, agent_id: int = 0,
                 distances: Optional[DistanceCache] = None,
                 windows: Optional[ObstacleWindows] = None):
        self.policy = policy
        self.variant = policy.variant
        self.gmap = gmap
        self.agent_id = int(agent_id)
        self.fov = self.variant.fov
        self.distances = distances if distances is not None else DistanceCache(gmap)
        self.windows = windows if windows is not None else ObstacleWindows(gmap, self.fov)
        self.set_goal(goal)
        self.reset_step()

    def set_goal(self, goal: Cell) -> None:
        """Take a new goal between two steps (lifelong).

        The A* path and the strategy switch (visit counts, mode) start afresh for
        it, as for a new episode.
        """
        self.goal = (int(goal[0]), int(goal[1]))
        sw = self.variant.switching
        self.switch = StrategySwitch(self.gmap.grid.shape, sw["delta"], sw["eta"],
                                     half_widths(self.fov), self.variant.strategy_switch)
        self._path: List[Cell] = []
        self._path_index: Dict[Cell, int] = {}

    @property
    def rounds(self) -> int:
        """Feature exchange rounds per step (the GNN's taps, else one)."""
        return self.variant.rounds

    def reset_step(self) -> None:
        """Forget the per-step data (called by :meth:`begin_step`)."""
        self.position: Optional[Cell] = None
        self.at_goal = False
        self.mode = LEARNED
        self.path: Optional[List[Cell]] = None
        self.neighbours: List[Neighbour] = []
        self.obs: Optional[np.ndarray] = None
        self.candidates: List[Neighbour] = []
        self.requests: Tuple[int, ...] = ()
        self.feature: Optional[np.ndarray] = None
        self.action = STAY
        self.logits: Optional[np.ndarray] = None  # the learned decision's, else None
        self._received: Dict[int, List[np.ndarray]] = {}
        self._taps: List[np.ndarray] = []

    # -- phase 1: state, path, observation, what to evaluate ---------------------
    def static_path(self, position: Cell) -> List[Cell]:
        """Return the static-map shortest path from ``position`` (cached; suffixes reused).

        :func:`path_along_field` is greedy on a fixed field, so the path from a
        cell of the cached path is that path's suffix: reuse is exact.
        """
        k = self._path_index.get(position)
        if k is None:
            path = path_along_field(self.distances.field(self.goal), position) or [position]
            self._path = path
            self._path_index = {c: i for i, c in enumerate(path)}
            k = 0
        return self._path[k:]

    def begin_step(self, position: Cell) -> str:
        """Start a step in ``position``: update the switch, the path; return the mode."""
        self.reset_step()
        self.position = (int(position[0]), int(position[1]))
        self.at_goal = self.position == self.goal
        self.mode = self.switch.begin_step(self.position, self.at_goal)
        if self.variant.use_path_channel or self.mode == EXPERT:
            self.path = self.static_path(self.position)
        return self.mode

    def expert_path(self) -> List[Cell]:
        """Return the way expert mode follows this step (``switching.route``, config/policy.yaml).

        ``static_path`` (the paper's, section 4.7): the static A* path.
        ``fov_detour``: the shortest way around the robots it sees
        (:func:`detour_path` over its FOV), the static path when it sees no way.
        Robots that meet on their static paths block each other under the idle
        shield, expert mode included; the detour walks around them.
        """
        if self.variant.switching["route"] == FOV_DETOUR:
            r, c = self.position
            detour = detour_path(self.gmap, self.distances.field(self.goal), self.position,
                                 [(r + dr, c + dc) for _, dr, dc in self.neighbours],
                                 half_widths(self.fov))
            if detour:
                return detour
        return self.path

    @property
    def deciding(self) -> bool:
        """Whether the learned policy decides this step (not at the goal, not in expert mode)."""
        return self.mode == LEARNED and not self.at_goal

    def observe(self, neighbours: Sequence[Neighbour],
                observation: Optional[np.ndarray] = None) -> np.ndarray:
        """Record what the sensor sees and build (or accept a batch-built) observation."""
        self.neighbours = sorted((int(j), int(dr), int(dc)) for j, dr, dc in neighbours)
        if observation is None:
            observation = build_observations(
                self.gmap, [self.position], [self.goal], [self.path], [self.neighbours],
                self.fov, self.variant.use_path_channel, self.windows)[0]
        self.obs = observation
        return observation

    def candidate_counterfactuals(self) -> np.ndarray:
        """Choose the candidates of ``S_i``; return their counterfactual observations.

        The observations (maybe none) are what the counterfactual test embeds;
        for the selections without counterfactuals the request set is final here.
        """
        v = self.variant
        self.candidates, self.requests = [], ()
        shape = (0,) + self.obs.shape
        relays = v.aggregator == GRAPH_FILTER
        if not (self.deciding or relays):
            return np.zeros(shape, dtype=np.uint8)
        if v.selection == "all_fov":
            self.requests = tuple(j for j, _, _ in self.neighbours)
        elif v.selection == "comm_range":
            self.requests = tuple(j for j, _, _ in within_range(self.neighbours, v.comm_range))
        else:
            gr, gc = self.goal[0] - self.position[0], self.goal[1] - self.position[1]
            goal = goal_projection(gr, gc, self.fov)
            path = intercepted_path(self.path, self.position, self.fov) \
                if v.quadrants_from == "goal_and_path" else []
            candidates = quadrant_candidates(self.neighbours, selected_quadrants(goal, path))
            if v.selection == "quadrants":
                self.requests = tuple(j for j, _, _ in candidates)
            elif candidates:
                self.candidates = candidates
                return counterfactual_observations(self.obs, candidates, self.fov)
        return np.zeros(shape, dtype=np.uint8)

    # -- phase 2: the embedding and the counterfactual test ----------------------
    def set_embedding(self, feature: np.ndarray, own_action: Optional[int] = None,
                      counterfactual_actions: Sequence[int] = ()) -> Tuple[int, ...]:
        """Store the own feature; with candidates, turn the skip actions into ``S_i``."""
        self.feature = feature
        self._taps = [feature]
        if self.candidates:
            self.requests = request_set(own_action, counterfactual_actions, self.candidates)
        return self.requests

    def think(self, position: Cell, neighbours: Sequence[Neighbour]) -> Tuple[int, ...]:
        """Phases 1-2 for this agent alone: returns ``S_i``, the ids to request from."""
        return think_together([self], [position], [neighbours])[0]

    # -- phase 3: exchange and decision -------------------------------------------
    @property
    def feature_array(self) -> np.ndarray:
        """The own feature as ``float32`` (exact: the engine puts it on a 24-bit grid)."""
        return self.feature.astype(np.float32)

    def message(self, round_: int = 0) -> np.ndarray:
        """Return what this agent serves in exchange round ``round_`` (feature or ``x^(r)``).

        A float64 array whose values are exactly float32 (send it as float32).
        """
        return self._taps[round_]

    def drop_unanswered(self, answered: Mapping[int, object]) -> Tuple[int, ...]:
        """Keep only the requests ``answered`` has a reply for; return the new ``S_i``.

        A networked robot whose request failed decides without that feature.
        """
        self.requests = tuple(j for j in self.requests if j in answered)
        return self.requests

    def receive(self, round_: int, messages: Mapping[int, object]) -> None:
        """Take the messages of round ``round_`` from the agents in ``requests``."""
        missing = [j for j in self.requests if j not in messages]
        if missing:
            raise KeyError(f"agent {self.agent_id}: no message from {missing}")
        self.store_messages(round_, [messages[j] for j in self.requests])
        if self.variant.aggregator == GRAPH_FILTER:
            _shift([self], round_, self.policy)

    def store_messages(self, round_: int, messages: Sequence) -> None:
        """Keep round ``round_``'s messages, one per ``requests`` entry, in that order.

        Unlike :meth:`receive` this runs no graph-filter round: a caller
        batching many brains runs it for all of them at once.
        """
        if len(messages) != len(self.requests):
            raise ValueError(f"agent {self.agent_id}: {len(messages)} messages for "
                             f"{len(self.requests)} requests")
        self._received[round_] = [as_float64(m) for m in messages]

    def received(self, round_: int) -> List[np.ndarray]:
        """Return the messages of round ``round_`` in ``requests`` order (none yet: empty)."""
        return self._received.get(round_, [])

    def decide(self, messages: Optional[Mapping[int, object]] = None) -> int:
        """Return this step's action (``messages``: the round-0 replies, if not received yet)."""
        if messages is not None and 0 not in self._received:
            self.receive(0, messages)
        return decide_together([self])[0]

    @property
    def transfers(self) -> int:
        """Features received this step: ``rounds * |S_i|``."""
        return self.rounds * len(self.requests)

    def preferences(self, step: int, rule: PreferenceRule) -> Tuple[int, ...]:
        """Return this step's full action order for the PIBT shield (after :meth:`decide`).

        From the logits of a learned decision by ``rule``; by distance to the goal
        in expert mode (its A* action first among equals) and at the goal, ties
        broken by the robot's draws for ``(rule.seed, robot id, step)``.
        """
        if self.logits is not None:
            return logit_preferences(self.logits, self.gmap, self.position, rule,
                                     self.agent_id, step, self.distances.field(self.goal))
        return distance_preferences(self.distances.field(self.goal), self.gmap,
                                    self.position, self.action,
                                    uniforms(rule.seed, self.agent_id, step))


def think_together(brains: Sequence[AgentBrain], positions: Sequence[Cell],
                   neighbours: Sequence[Sequence[Neighbour]]) -> List[Tuple[int, ...]]:
    """:meth:`AgentBrain.think` for several agents of one policy in one batch.

    Each agent's observation is still its own (built from its own sensor); only
    the network evaluations are batched, and the exact engine gives every agent
    the bits it would get alone.  A process hosting several robots uses this.
    """
    policy = _one_policy(brains)
    for b, position, seen in zip(brains, positions, neighbours, strict=True):
        b.begin_step(position)
        b.observe(seen)
    _embed_and_select(policy, brains)
    return [b.requests for b in brains]


def decide_together(brains: Sequence[AgentBrain]) -> List[int]:
    """:meth:`AgentBrain.decide` for several agents of one policy (messages received)."""
    return _decide(_one_policy(brains), brains)


def _one_policy(brains: Sequence[AgentBrain]) -> Policy:
    policy = brains[0].policy
    if any(b.policy is not policy for b in brains):
        raise ValueError("brains thought or decided together need one policy")
    return policy


def _embed_and_select(policy: Policy, brains: Sequence[AgentBrain]) -> None:
    """Phase 2 for any set of brains in one batch: own + counterfactual embeddings, ``S_i``."""
    groups = [b.candidate_counterfactuals() for b in brains]
    rows = [b.obs[None] for b in brains] + [g for g in groups if len(g)]
    feats = policy.embed(np.concatenate(rows))
    n = len(brains)
    need = [i for i, g in enumerate(groups) if len(g)]
    if not need:
        for i, b in enumerate(brains):
            b.set_embedding(feats[i])
        return
    cf_start = n
    sel_rows, spans = [], []
    for i in need:
        sel_rows.append(feats[i:i + 1])
        k = len(groups[i])
        sel_rows.append(feats[cf_start:cf_start + k])
        spans.append((i, k))
        cf_start += k
    actions = policy.skip_actions(np.concatenate(sel_rows))
    at = 0
    chosen = {}
    for i, k in spans:
        chosen[i] = (actions[at], actions[at + 1:at + 1 + k])
        at += 1 + k
    for i, b in enumerate(brains):
        own, cf = chosen.get(i, (None, ()))
        b.set_embedding(feats[i], own, cf)


def _shift(brains: Sequence[AgentBrain], round_: int, policy: Policy) -> None:
    """One graph-filter round for ``brains`` (their received round messages) in one batch."""
    h = brains[0].feature.shape[0]
    messages = [b.received(round_) for b in brains]
    neigh = _stack_neighbours(messages, h)
    mask = np.zeros(neigh.shape[:2], dtype=bool)
    for q, rows in enumerate(messages):
        mask[q, :len(rows)] = True
    shifted = policy.engine.shift(neigh, mask)
    for q, b in enumerate(brains):
        b._taps.append(shifted[q])


def _decide(policy: Policy, brains: Sequence[AgentBrain]) -> List[int]:
    """Phase 3 for any set of brains: the learned ones in one batch, the rest by rule.

    Each brain keeps its ``action`` and, when learned, its ``logits``.
    """
    for b in brains:
        b.logits = None
        b.action = b.switch.expert_action(b.expert_path()) \
            if b.mode == EXPERT and not b.at_goal else STAY
    group = [b for b in brains if b.deciding]
    if group:
        engine = policy.engine
        if policy.variant.aggregator == GRAPH_FILTER:
            taps = [np.stack([b._taps[k] for b in group])
                    for k in range(policy.variant.rounds + 1)]
            logits = engine.logits(engine.graph_filter(taps))
        else:
            logits = policy.aggregate_logits_batch(
                [b.feature for b in group], [b.received(0) for b in group])
        for b, row, a in zip(group, logits, argmax_actions(logits)):
            b.logits, b.action = row, a
    return [b.action for b in brains]


@dataclass
class StepResult:
    """One step of all agents.

    ``proposed``: what each agent chose; ``preferences[i]``: its full action
    order (what the PIBT shield uses); ``actions``: after collision shielding
    (equal to ``proposed`` when shielding is off); ``transfers[i]``: features
    agent ``i`` received; ``requests[i]``: from whom (``S_i``); ``modes[i]``:
    ``"learned"`` or ``"expert"``.
    """

    actions: List[int]
    proposed: List[int]
    transfers: List[int]
    requests: List[Tuple[int, ...]]
    modes: List[str]
    preferences: List[Tuple[int, ...]] = field(default_factory=list)


class Planner:
    """All agents of one case, stepped together through the per-agent API.

    ``shielding`` (``config/sim.yaml``'s section, resolved by the caller) picks the arbiter;
    :meth:`step` is one episode step, so call it in step order from the starts.
    """

    def __init__(self, policy: Policy, gmap: GridMap, goals: Sequence[Cell],
                 shielding: ShieldSettings, distances: Optional[DistanceCache] = None):
        self.policy = policy
        self.gmap = gmap
        self.goals = [(int(g[0]), int(g[1])) for g in goals]
        self.distances = distances if distances is not None else DistanceCache(gmap)
        self.windows = ObstacleWindows(gmap, policy.variant.fov)
        self.arbiter = Arbiter(shielding, gmap, self.goals, self.distances)
        self.brains = [AgentBrain(policy, gmap, g, i, self.distances, self.windows)
                       for i, g in enumerate(self.goals)]
        self.features: Optional[np.ndarray] = None
        self.steps = 0

    def set_goal(self, robot: int, goal: Cell, position: Cell) -> None:
        """Give ``robot`` (now at ``position``) its next goal, between two steps (lifelong)."""
        self.goals[robot] = (int(goal[0]), int(goal[1]))
        self.brains[robot].set_goal(goal)
        self.arbiter.set_goal(robot, goal, position)

    def step(self, positions: Sequence[Cell], shielding: bool = True) -> StepResult:
        """Decide one step for every agent from their current ``positions``."""
        positions = [(int(p[0]), int(p[1])) for p in positions]
        if len(positions) != len(self.brains):
            raise ValueError(f"{len(positions)} positions for {len(self.brains)} agents")
        v = self.policy.variant
        modes = [b.begin_step(p) for b, p in zip(self.brains, positions)]
        seen = visible_neighbours(positions, v.fov)
        obs = build_observations(self.gmap, positions, self.goals,
                                 [b.path for b in self.brains], seen, v.fov,
                                 v.use_path_channel, self.windows)
        for b, s, o in zip(self.brains, seen, obs):
            b.observe(s, o)
        _embed_and_select(self.policy, self.brains)
        for r in range(v.rounds):
            talking = [b for b in self.brains if b.requests or
                       (v.aggregator == GRAPH_FILTER)]
            for b in talking:
                b.store_messages(r, [self.brains[j].message(r) for j in b.requests])
            if v.aggregator == GRAPH_FILTER and talking:
                _shift(talking, r, self.policy)
        proposed = _decide(self.policy, self.brains)
        self.features = np.stack([b.feature for b in self.brains])
        rule = self.arbiter.settings.rule
        prefs = [b.preferences(self.steps, rule) for b in self.brains] \
            if self.arbiter.kind == PIBT else []
        actions = self.arbiter.resolve(positions, proposed, prefs or None) if shielding \
            else list(proposed)
        self.steps += 1
        return StepResult(actions=actions, proposed=proposed,
                          transfers=[b.transfers for b in self.brains],
                          requests=[b.requests for b in self.brains], modes=modes,
                          preferences=prefs)
