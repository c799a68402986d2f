"""The step API: independent per-agent brains reproduce the batched planner bit for bit."""

import copy

import numpy as np
import pytest
import torch

from gatgs_ros.core.arbiter import Arbiter, ShieldSettings
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.policy.api import AgentBrain, Planner, Policy, think_together
from gatgs_ros.policy.observation import fov_shape, visible_neighbours
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.settings import load_variant, sim_settings

torch.set_num_threads(1)


def _twin_policies(variant, seed=1):
    """Return two policies with the same weights: caches on and off, no shared state."""
    a = Policy.untrained(variant, seed=seed, gain=8.0)
    v = load_variant(variant, {"inference": {"embedding_cache": 0}})
    return a, Policy(copy.deepcopy(a.net), v)


SIM = sim_settings()


def _settings(shield, preferences="sampled") -> ShieldSettings:
    return SIM.with_shielding({"shield": shield, "preferences": preferences}).shielding


def _robots_step(brains, positions, fov, arbiter, t):
    """Step every robot as a ROS agent would: alone, with local information only."""
    seen = visible_neighbours(positions, fov)  # what grid_sim tells each robot
    requests = [b.think(p, s) for b, p, s in zip(brains, positions, seen)]
    served = {b.agent_id: b.feature_array for b in brains}  # float32 on the wire
    rounds = brains[0].rounds
    if rounds > 1:  # the GNN: one message per neighbour per round
        for r in range(rounds):
            msgs = {b.agent_id: b.message(r).astype(np.float32) for b in brains}
            for b, req in zip(brains, requests):
                b.receive(r, {j: msgs[j] for j in req})
        proposed = [b.decide() for b in brains]
    else:
        proposed = [b.decide({j: served[j] for j in req}) for b, req in zip(brains, requests)]
    prefs = [b.preferences(t, arbiter.settings.rule) for b in brains]
    actions = arbiter.resolve(positions, proposed, prefs)  # grid_sim's part
    return actions, proposed, requests, [b.transfers for b in brains]


@pytest.mark.parametrize("variant,preset,seed,shield", [
    ("gat_gs", "20x20_10", 0, "idle"), ("gat_gs", "20x20_10", 3, "pibt"),
    ("gat_gs", "28x28_20", 1, "pibt"), ("gat_g", "20x20_10", 0, "pibt"),
    ("gat_gq", "28x28_20", 2, "idle"),
    ("gat_s", "20x20_10", 2, "idle"), ("gnn", "20x20_10", 0, "pibt"),
    ("magat_b", "20x20_10", 0, "idle"),
])
def test_brains_reproduce_planner(variant, preset, seed, shield):
    """Check actions, requests, transfers and features match step by step, bitwise."""
    case = generate_cases(preset, 1, seed)[0]
    planner_policy, robot_policy = _twin_policies(variant)
    planner = Planner(planner_policy, case.gmap, case.goals, _settings(shield))
    # each robot owns its brain, its A* cache and nothing else of the others
    brains = [AgentBrain(robot_policy, case.gmap, g, i) for i, g in enumerate(case.goals)]
    arbiter = Arbiter(_settings(shield), case.gmap, case.goals)
    positions = list(case.starts)
    total = 0
    for t in range(40):
        step = planner.step(positions)
        actions, proposed, requests, transfers = _robots_step(
            brains, positions, robot_policy.variant.fov, arbiter, t)
        assert proposed == step.proposed
        assert actions == step.actions
        assert requests == step.requests
        assert transfers == step.transfers
        assert np.array_equal(planner.features, np.stack([b.feature for b in brains]))
        total += sum(transfers)
        positions = apply_actions(positions, actions)
    assert total > 0  # the communication paths were exercised


def test_simulator_is_a_loop_over_the_planner():
    """Check simulate() gives the trajectories and transfers of a manual planner loop."""
    case = generate_cases("20x20_10", 1, 5)[0]
    policy, _ = _twin_policies("gat_gs", seed=2)
    res = simulate(case, policy, time_limit=30, settings=SIM)
    planner = Planner(Policy(copy.deepcopy(policy.net), policy.variant), case.gmap,
                      case.goals, SIM.shielding)
    positions = list(case.starts)
    for t in range(res.steps):
        step = planner.step(positions)
        assert step.transfers == res.transfers[t]
        assert step.modes == res.modes[t]
        positions = apply_actions(positions, step.actions)
        assert positions == [p[t + 1] for p in res.paths]


def test_step_rejects_wrong_agent_count():
    """Check a position list of the wrong length is refused."""
    case = generate_cases("20x20_10", 1, 0)[0]
    planner = Planner(Policy.untrained("gat_gs"), case.gmap, case.goals, SIM.shielding)
    with pytest.raises(ValueError):
        planner.step(case.starts[:-1])


def test_missing_reply_is_an_error():
    """Check deciding without the features of every requested agent raises."""
    gmap = GridMap(np.zeros((8, 8), dtype=np.uint8))
    brain = AgentBrain(Policy.untrained("gat_g"), gmap, (0, 0), 0)
    requests = brain.think((3, 3), [(4, 1, 1)])
    assert requests == (4,)
    with pytest.raises(KeyError):
        brain.decide({})
    with pytest.raises(ValueError, match="1 requests"):
        brain.store_messages(0, [])
    brain.store_messages(0, [np.ones(64, dtype=np.float32)])
    assert len(brain.received(0)) == 1 and brain.received(1) == []


@pytest.mark.parametrize("variant", ["gat_gs", "gat_s", "gat_g"])
def test_thinking_together_equals_thinking_alone(variant):
    """Check one batch of robots' thinks gives each the requests and bits it gets alone.

    A process hosting several robots batches their thinks (``think_together``);
    the reference is each robot thinking alone with a policy of its own.  Both sets
    of brains see the same positions, driven by the lone robots' decisions.
    """
    case = generate_cases("20x20_10", 1, 4)[0]
    batched_policy, alone_policy = _twin_policies(variant)
    together = [AgentBrain(batched_policy, case.gmap, g, i) for i, g in enumerate(case.goals)]
    alone = [AgentBrain(alone_policy, case.gmap, g, i) for i, g in enumerate(case.goals)]
    positions = list(case.starts)
    asked = 0
    for _ in range(12):
        seen = visible_neighbours(positions, alone_policy.variant.fov)
        requests = think_together(together, positions, seen)
        expected = [b.think(p, s) for b, p, s in zip(alone, positions, seen)]
        assert requests == expected
        for a, b in zip(together, alone):
            assert np.array_equal(a.feature, b.feature)
        asked += sum(len(r) for r in expected)
        served = {b.agent_id: b.feature_array for b in alone}
        actions = [b.decide({j: served[j] for j in r}) for b, r in zip(alone, expected)]
        positions = apply_actions(positions, actions)
    assert asked > 0


def test_thinking_together_needs_one_policy():
    """Check brains of two policies are refused rather than batched on one."""
    case = generate_cases("20x20_10", 1, 0)[0]
    a, b = _twin_policies("gat_gs")
    brains = [AgentBrain(p, case.gmap, case.goals[i], i) for i, p in enumerate((a, b))]
    with pytest.raises(ValueError, match="need one policy"):
        think_together(brains, case.starts[:2], [[], []])


@pytest.mark.parametrize("variant", ["gat_gs", "gnn", "magat_b"])
def test_warm_up_caches_nothing_and_changes_no_result(variant):
    """Check a warmed-up policy gives the bits of a fresh one and keeps no cache entry."""
    case = generate_cases("20x20_10", 1, 0)[0]
    warm, fresh = _twin_policies(variant)
    warm.warm_up()
    assert warm.cache_hits == warm.cache_misses == 0
    # nothing cached: the zero observation of the warm-up is computed afresh
    warm.embed(np.zeros((1, 4, *fov_shape(warm.variant.fov)), np.uint8))
    assert (warm.cache_hits, warm.cache_misses) == (0, 1)
    seen = visible_neighbours(list(case.starts), fresh.variant.fov)
    brains = [[AgentBrain(p, case.gmap, g, i) for i, g in enumerate(case.goals)]
              for p in (warm, fresh)]
    for b in brains:
        think_together(b, list(case.starts), seen)
    for a, b in zip(*brains):
        assert a.requests == b.requests and np.array_equal(a.feature, b.feature)
