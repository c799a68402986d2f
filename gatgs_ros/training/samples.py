"""Training samples: expert team steps turned into the policy's own inputs.

For each time step of an expert trajectory (a *team step*), every agent gets
what :class:`gatgs_ros.policy.api.Planner` would give it in that state, built
by the very same code: :meth:`AgentBrain.begin_step` (static A* path),
:func:`visible_neighbours`, :func:`build_observations`,
:meth:`AgentBrain.candidate_counterfactuals` (quadrant candidates ``N'_i``
and their counterfactual observations ``o_{i,-j}`` for GAT-GS/GAT-S; the
final request set for GAT-G, GNN and MAGAT-B).  Strategy switching is off
(training imitates the learned policy).

What depends on the *current* model, the request-reply set ``S_i`` of
GAT-GS/GAT-S, is computed per minibatch (:func:`make_batch`): CNN + MLP with
the aggregation skipped, in eval mode under ``no_grad``, then
:func:`gatgs_ros.policy.selection.asked` (Eq. 2).

Only agents that decide (not at their goal) carry a loss; agents at their goal
are still nodes of the graph (they serve their features, and relay in the GNN),
as in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence

import numpy as np
import torch

from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import GridMap
from gatgs_ros.policy.api import AgentBrain, Policy
from gatgs_ros.policy.observation import ObstacleWindows, build_observations, visible_neighbours
from gatgs_ros.policy.selection import asked
from gatgs_ros.policy.variants import GRAPH_FILTER, VariantConfig
from gatgs_ros.settings import load_variant

from . import symmetry
from .timing import StageTimer

COUNTERFACTUAL = "quadrant_counterfactual"


def training_variant(name: str) -> VariantConfig:
    """Variant ``name`` with strategy switching off: what training imitates and rolls out."""
    return load_variant(name, {"variants": {name: {"strategy_switch": False}}})


@dataclass
class SampleSet:
    """Team steps of one variant, flat in memory.

    ``obs [N, M, 4, r_h, r_w]`` uint8, ``target [N, M]`` expert actions,
    ``decide [N, M]`` loss mask, ``fixed [N, M, K]`` request sets that do not
    depend on the model (``-1`` padded; agent indexes within the team step),
    and for the counterfactual selection the candidates: ``cand [N, M, K]``
    (agent indexes, ``-1`` padded), ``cf_obs [R, 4, r_h, r_w]`` their
    ``o_{i,-j}`` with ``cf_start [N, M]`` the first row of each agent's block
    (rows in candidate order).
    """

    counterfactual: bool
    obs: List[np.ndarray] = field(default_factory=list)
    target: List[np.ndarray] = field(default_factory=list)
    decide: List[np.ndarray] = field(default_factory=list)
    lists: List[List[tuple]] = field(default_factory=list)
    cf_obs: List[np.ndarray] = field(default_factory=list)
    cf_start: List[np.ndarray] = field(default_factory=list)
    _cf_rows: int = 0
    _frozen: Optional[dict] = None

    def __len__(self) -> int:
        """Return the number of team steps."""
        return len(self.obs)

    def add(self, obs, target, decide, lists, cf_blocks) -> None:
        """Append one team step (see :func:`team_step_inputs`)."""
        self._frozen = None
        self.obs.append(obs)
        self.target.append(np.asarray(target, dtype=np.int64))
        self.decide.append(np.asarray(decide, dtype=bool))
        self.lists.append([tuple(x) for x in lists])
        starts = np.full(len(lists), -1, dtype=np.int64)
        for i, block in enumerate(cf_blocks):
            if len(block):
                starts[i] = self._cf_rows
                self.cf_obs.append(block)
                self._cf_rows += len(block)
        self.cf_start.append(starts)

    def extend(self, other: "SampleSet") -> None:
        """Append every team step of ``other``."""
        for n in range(len(other)):
            blocks = []
            for i, s in enumerate(other.cf_start[n]):
                k = len(other.lists[n][i]) if other.counterfactual else 0
                blocks.append(other._cf_block(s, k))
            self.add(other.obs[n], other.target[n], other.decide[n], other.lists[n], blocks)

    def _cf_block(self, start: int, k: int) -> np.ndarray:
        if start < 0 or k == 0:
            return np.zeros((0,) + self.obs[0].shape[1:], dtype=np.uint8)
        return self.frozen()["cf_obs"][start:start + k]

    def frozen(self) -> dict:
        """Stacked numpy arrays (rebuilt after additions)."""
        if self._frozen is None:
            idx = _padded(self.lists, self.obs[0].shape[0])
            shape = self.obs[0].shape[1:]
            self._frozen = {
                "obs": np.stack(self.obs), "target": np.stack(self.target),
                "decide": np.stack(self.decide), "lists": idx,
                "cf_obs": (np.concatenate(self.cf_obs) if self.cf_obs
                           else np.zeros((0,) + shape, dtype=np.uint8)),
                "cf_start": np.stack(self.cf_start)}
        return self._frozen

    def decisions(self) -> int:
        """Agent samples that carry a loss."""
        return int(sum(int(d.sum()) for d in self.decide))


class TeamStepBuilder:
    """The policy's per-agent inputs for any state of one case (one brain per agent)."""

    def __init__(self, policy: Policy, gmap: GridMap, goals: Sequence,
                 distances: Optional[DistanceCache] = None):
        self.variant = policy.variant
        self.gmap = gmap
        self.goals = [(int(g[0]), int(g[1])) for g in goals]
        self.distances = distances if distances is not None else DistanceCache(gmap)
        self.windows = ObstacleWindows(gmap, self.variant.fov)
        self.brains = [AgentBrain(policy, gmap, g, i, self.distances, self.windows)
                       for i, g in enumerate(self.goals)]

    def inputs(self, positions: Sequence):
        """``(obs [M, ...], decide [M], lists, cf_blocks)`` as :class:`Planner` builds them.

        ``lists[i]`` are the candidates ``N'_i`` (counterfactual selection) or
        the final request set (other selections), agent ids ascending.
        """
        v = self.variant
        positions = [(int(p[0]), int(p[1])) for p in positions]
        for b, p in zip(self.brains, positions):
            b.begin_step(p)
        seen = visible_neighbours(positions, v.fov)
        obs = build_observations(self.gmap, positions, self.goals,
                                 [b.path for b in self.brains], seen, v.fov,
                                 v.use_path_channel, self.windows)
        lists, blocks = [], []
        for b, s, o in zip(self.brains, seen, obs):
            b.observe(s, o)
            block = b.candidate_counterfactuals()
            if v.selection == COUNTERFACTUAL:
                lists.append(tuple(int(n[0]) for n in b.candidates))
            else:
                lists.append(tuple(int(j) for j in b.requests))
            blocks.append(block)
        decide = [b.deciding for b in self.brains]
        return obs, decide, lists, blocks


def add_trajectory(samples: SampleSet, policy: Policy, gmap: GridMap, goals,
                   paths: np.ndarray, actions: np.ndarray,
                   distances: Optional[DistanceCache] = None) -> int:
    """Append the team steps of one expert trajectory (``paths [T+1, M, 2]``); return ``T``."""
    builder = TeamStepBuilder(policy, gmap, goals, distances)
    steps = int(actions.shape[0])
    for t in range(steps):
        obs, decide, lists, blocks = builder.inputs(paths[t].tolist())
        samples.add(obs, actions[t], decide, lists, blocks)
    return steps


def selection_policy(variant: VariantConfig) -> Policy:
    """Return a policy object used only for its variant logic while building samples."""
    return Policy.untrained(variant, seed=0)


@dataclass
class Batch:
    """One minibatch in :meth:`gatgs_ros.policy.model.PolicyNet.forward`'s layout."""

    obs: torch.Tensor
    neighbours: torch.Tensor
    target: torch.Tensor
    decide: torch.Tensor
    requests: int
    # With ``counterfactuals``: the ``o_{i,-j}`` of every candidate ``j`` (rows in
    # candidate order), the batch row of ``i`` and ``j``'s slot in that row's
    # ``neighbours``.
    cf_obs: Optional[torch.Tensor] = None
    cf_owner: Optional[torch.Tensor] = None
    cf_slot: Optional[torch.Tensor] = None

    def to(self, device) -> "Batch":
        """Return the batch with its tensors on ``device``."""
        if self.obs.device == torch.device(device):
            return self
        cf = [None if t is None else t.to(device)
              for t in (self.cf_obs, self.cf_owner, self.cf_slot)]
        return Batch(self.obs.to(device), self.neighbours.to(device), self.target.to(device),
                     self.decide.to(device), self.requests, *cf)


def _as_images(obs: np.ndarray) -> torch.Tensor:
    """Float tensor of uint8 observations in channels-last layout.

    Same values; torch's CPU max-pooling (and its backward) on these small
    images runs several times faster in this layout (see bench/training.py).
    """
    return torch.from_numpy(obs).float().contiguous(memory_format=torch.channels_last)


@dataclass
class _Candidates:
    """Every candidate of the deciding agents of some team steps, one row each.

    Owners (agents with candidates) in team-step then agent order: ``q`` the
    position in ``steps``, ``i`` the agent, ``k`` its number of candidates.
    Rows in owner then candidate order: ``owner`` (index into the owners),
    ``slot`` (the candidate's position in its owner's list), ``agent`` (the
    candidate's id) and ``cf`` (its ``o_{i,-j}`` in ``f["cf_obs"]``).
    """

    q: np.ndarray
    i: np.ndarray
    k: np.ndarray
    owner: np.ndarray
    slot: np.ndarray
    agent: np.ndarray
    cf: np.ndarray


def _candidates(f: dict, steps: np.ndarray) -> _Candidates:
    """Return the candidates of team steps ``steps`` (arrays, no per-agent Python)."""
    starts = f["cf_start"][steps]
    q, i = np.nonzero(starts >= 0)
    lists = f["lists"][steps[q], i]
    k = (lists >= 0).sum(1)
    owner = np.repeat(np.arange(len(q)), k)
    slot = np.arange(len(owner)) - np.repeat(np.cumsum(k) - k, k)
    return _Candidates(q, i, k, owner, slot, lists[owner, slot], starts[q, i][owner] + slot)


def _turned(images: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """Apply symmetry ``turns[r]`` to ``images[r]`` (``images`` itself when all are 0)."""
    if not turns.any():
        return images
    out = np.empty_like(images)
    for k in np.unique(turns):
        rows = turns == k
        out[rows] = symmetry.transform(images[rows], int(k))
    return out


def _counterfactual_sets(net, f: dict, steps: np.ndarray, m: int,
                         turns: np.ndarray) -> np.ndarray:
    """``S_i`` of team steps ``steps`` with the current ``net`` (eval, no grad), ``[B, M, K]``.

    Agent ids ascending, ``-1`` padded on the right (:func:`_padded`'s layout).
    ``turns[q]``: the symmetry applied to team step ``steps[q]``'s pictures.
    """
    c = _candidates(f, steps)
    out = np.full((len(steps), m, 1), -1, dtype=np.int64)
    if not len(c.q):
        return out
    x = np.concatenate([_turned(f["obs"][steps[c.q], c.i], turns[c.q]),
                        _turned(f["cf_obs"][c.cf], turns[c.q][c.owner])])
    with torch.inference_mode():
        x = _as_images(x).to(next(net.parameters()).device)
        actions = net.skip_logits(net.cnn.folded_forward(x)).argmax(1).cpu().numpy()
    ask = asked(actions[:len(c.q)][c.owner], actions[len(c.q):])
    before = np.cumsum(ask) - ask  # asked rows before each row
    first = np.cumsum(c.k) - c.k  # each owner's first row
    position = before - before[first][c.owner]
    width = max(1, int(np.bincount(c.owner[ask], minlength=1).max()))
    out = np.full((len(steps), m, width), -1, dtype=np.int64)
    owner = c.owner[ask]
    out[c.q[owner], c.i[owner], position[ask]] = c.agent[ask]
    return out


def make_batch(samples: SampleSet, steps: np.ndarray, net, select: bool = True,
               timer: Optional[StageTimer] = None, needed_only: bool = False,
               turns: Optional[Sequence[int]] = None, counterfactuals: bool = False) -> Batch:
    """Minibatch of team steps ``steps``; selects ``S_i`` with ``net`` where the variant does.

    ``select=False`` keeps every candidate ``N'_i`` of a counterfactual variant
    (the quadrant agents), skipping the request-reply filter.  Rows are the
    ``len(steps) * M`` agents in order, or with ``needed_only`` only those the
    loss depends on (:func:`needed_rows`).  ``turns[q]`` (default none) is the
    grid symmetry (:mod:`gatgs_ros.training.symmetry`) applied to team step
    ``steps[q]``: its observations turned, its expert actions relabelled.
    ``counterfactuals`` (a counterfactual variant with ``select=False``) adds
    every candidate's ``o_{i,-j}`` (:class:`Batch`), for the selection loss.
    ``timer`` receives the stages ``selection`` and ``batch``.
    """
    timer = timer or StageTimer(enabled=False)
    f = samples.frozen()
    m = f["obs"].shape[1]
    b = len(steps)
    turns = np.zeros(b, dtype=np.int64) if turns is None else np.asarray(turns)
    counterfactual = samples.counterfactual and select
    if counterfactuals and (select or not samples.counterfactual):
        raise ValueError("counterfactual rows need a counterfactual variant's candidates "
                         "as request sets (select=False)")
    if counterfactual:
        with timer("selection"):
            sets = _counterfactual_sets(net, f, steps, m, turns)
    with timer("batch"):
        lists = sets if counterfactual else f["lists"][steps]
        offset = (np.arange(b) * m)[:, None, None]
        rows = np.where(lists >= 0, lists + offset, -1).reshape(b * m, lists.shape[2])
        requests = int((rows >= 0).sum())
        width = max(1, int((rows >= 0).sum(1).max(initial=0)))  # rows are left-aligned
        neigh = torch.from_numpy(np.ascontiguousarray(rows[:, :width]))
        obs, target = f["obs"][steps], f["target"][steps]
        if turns.any():
            obs = _turned(obs, turns)
            target = np.stack([symmetry.action_map(int(k))[t] for t, k in zip(target, turns)])
        obs = obs.reshape((b * m,) + obs.shape[2:])
        target = torch.from_numpy(target.reshape(-1))
        decide = torch.from_numpy(f["decide"][steps].reshape(-1))
        index = torch.arange(b * m)
        if needed_only:
            keep = needed_rows(decide, neigh, _hops(net))
            index = torch.full((b * m,), -1, dtype=torch.long)
            index[keep] = torch.arange(len(keep))
            kept = neigh[keep]
            neigh = torch.where(kept >= 0, index[kept.clamp(min=0)], kept)
            obs, target, decide = obs[keep.numpy()], target[keep], decide[keep]
        cf = _counterfactual_rows(f, steps, turns, index) if counterfactuals else ()
        return Batch(_as_images(obs), neigh, target, decide, requests, *cf)


def _counterfactual_rows(f: dict, steps: np.ndarray, turns: np.ndarray, index: torch.Tensor):
    """``(cf_obs, cf_owner, cf_slot)`` of every candidate of team steps ``steps``.

    ``index`` maps a team-step row (``q * M + i``) to its batch row.
    """
    c = _candidates(f, steps)
    rows = torch.from_numpy(c.q * f["obs"].shape[1] + c.i)
    return (_as_images(_turned(f["cf_obs"][c.cf], turns[c.q][c.owner])),
            index[rows][torch.from_numpy(c.owner)], torch.from_numpy(c.slot))


def _padded(sets: List[List[tuple]], m: int) -> np.ndarray:
    """``[B, M, K]`` agent indexes of per-agent sets, ``-1`` padded on the right."""
    width = max((len(x) for row in sets for x in row), default=0)
    out = np.full((len(sets), m, max(width, 1)), -1, dtype=np.int64)
    for n, row in enumerate(sets):
        for i, x in enumerate(row):
            out[n, i, :len(x)] = x
    return out


def _hops(net) -> int:
    """How many exchange rounds an agent's logits depend on (GNN: its taps)."""
    return int(net.aggregator.taps) if net.aggregator_kind == GRAPH_FILTER else 1


def needed_rows(decide: torch.Tensor, neighbours: torch.Tensor, hops: int) -> torch.Tensor:
    """Rows the loss depends on: deciding agents and whom they hear, ``hops`` rounds deep.

    An agent that neither decides nor is heard (directly, or through a relay
    of the GNN's taps) adds only work; leaving it out changes no logit of a
    deciding agent in eval mode (in train mode, BatchNorm's batch statistics
    then cover the agents that matter).  Ascending row indexes.
    """
    needed = decide.clone()
    for _ in range(hops):
        heard = neighbours[needed]
        needed[heard[heard >= 0]] = True
    return needed.nonzero().flatten()
