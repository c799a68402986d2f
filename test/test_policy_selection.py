"""Selective communication (section 4.4.1): the quadrant rule and the request-reply test."""

import numpy as np
import pytest
import torch

from gatgs_ros.core.grid import STAY, UP, GridMap
from gatgs_ros.policy.api import AgentBrain, Policy
from gatgs_ros.policy.model import PolicyNet
from gatgs_ros.policy.observation import AGENTS
from gatgs_ros.policy.selection import (
    Q1, Q2, Q3, Q4, counterfactual_observations, quadrant_candidates, quadrants_of,
    request_set, selected_quadrants, within_range,
)
from gatgs_ros.settings import load_variant

torch.set_num_threads(1)

TINY = {"model": {"cnn": {"channels": [4, 4, 4], "features": 4},
                  "gat": {"heads": 1, "head_features": 4}, "mlp": {"hidden": [4]}}}


def test_quadrants_of_axes_and_centre():
    """Check axis cells belong to both adjacent quadrants and the centre to all four."""
    assert quadrants_of(-2, 1) == Q1
    assert quadrants_of(-2, -1) == Q2
    assert quadrants_of(2, -1) == Q3
    assert quadrants_of(2, 1) == Q4
    assert quadrants_of(-3, 0) == Q1 | Q2
    assert quadrants_of(0, -3) == Q2 | Q3
    assert quadrants_of(3, 0) == Q3 | Q4
    assert quadrants_of(0, 2) == Q1 | Q4
    assert quadrants_of(0, 0) == Q1 | Q2 | Q3 | Q4


def test_selected_quadrants_from_goal_and_path():
    """Check Q'_i unites the goal projection's and the path cells' quadrants, centre skipped."""
    assert selected_quadrants((-3, -2)) == Q2
    assert selected_quadrants((-3, -2), [(0, 0), (-1, 0), (-2, 0)]) == Q1 | Q2
    assert selected_quadrants((3, 3), [(0, 0), (0, 1), (1, 1)]) == Q1 | Q4
    assert selected_quadrants((0, 0), [(0, 0)]) == 0


def test_quadrant_candidates_and_range():
    """Check N'_i keeps the neighbours in the selected quadrants, ids ascending."""
    seen = [(7, 2, 1), (3, -1, -2), (5, -2, 2), (1, 0, 3)]
    assert quadrant_candidates(seen, Q2) == [(3, -1, -2)]
    assert quadrant_candidates(seen, Q1 | Q2) == [(1, 0, 3), (3, -1, -2), (5, -2, 2)]
    assert quadrant_candidates(seen, Q4) == [(1, 0, 3), (7, 2, 1)]
    assert within_range(seen, 2.5) == [(3, -1, -2), (7, 2, 1)]


def test_counterfactual_observation_blanks_only_that_agent():
    """Check o_{i,-j} differs from o_i in channel 4 at j's cell only."""
    obs = np.zeros((4, 7, 7), dtype=np.uint8)
    obs[AGENTS, 2, 1] = obs[AGENTS, 1, 5] = 1
    obs[0, 0, :] = 1
    cf = counterfactual_observations(obs, [(4, -1, -2), (9, -2, 2)], (7, 7))
    assert cf.shape == (2, 4, 7, 7)
    for k, (r, c) in enumerate([(2, 1), (1, 5)]):
        diff = np.argwhere(cf[k] != obs)
        assert diff.tolist() == [[AGENTS, r, c]]
    assert request_set(STAY, [UP, STAY], [(4, -1, -2), (9, -2, 2)]) == (4,)


def _tiny_policy():
    """Return a hand-wired policy: STAY iff an agent is in the FOV's top-left block, else UP.

    Identity convolutions and 2x2 poolings reduce channel 4 to its four 4x4
    blocks; the third convolution reads the top-left block (offsets dr, dc in
    [-3, 0]) only; the MLP turns its presence into STAY, its absence into UP.
    """
    v = load_variant("gat_gs", TINY)
    net = PolicyNet(v.architecture())
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        blocks = list(net.cnn.blocks)
        for i in (0, 4):
            for c in range(4):
                blocks[i].weight[c, c, 1, 1] = 1.0
        blocks[8].weight[0, AGENTS, 0, 0] = 1.0
        for i in (1, 5, 9):
            bn = blocks[i]
            bn.weight.fill_(1.0)
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0)
            bn.eps = 0.0
        net.cnn.fc.weight.copy_(torch.eye(4))
        net.mlp.layers[0].weight.copy_(torch.eye(4))
        last = net.mlp.layers[1]
        last.weight[STAY, 0] = 2.0
        last.bias.fill_(-1.0)
        last.bias[UP] = 1.0
        last.bias[STAY] = 0.0
    return Policy(net, v)


def _brain(policy):
    gmap = GridMap(np.zeros((20, 20), dtype=np.uint8))
    # from (10, 10) the static path to (3, 5) goes up first: Q' = Q1 | Q2 (upper half)
    return AgentBrain(policy, gmap, (3, 5), agent_id=0)


def test_counterfactual_selects_exactly_the_decisive_neighbours():
    """Check S_i holds exactly the candidates whose removal changes the arg-max action."""
    policy = _tiny_policy()
    a, b, c, d = (1, -1, -2), (2, -2, 2), (3, 2, 1), (4, -3, -3)
    brain = _brain(policy)
    # A (top-left) decides STAY; removing it gives UP.  B is a candidate whose
    # removal changes nothing; C lies below the agent, outside Q'.
    assert brain.think((10, 10), [c, b, a]) == (1,)
    assert [n[0] for n in brain.candidates] == [1, 2]
    own = policy.skip_actions(policy.embed(brain.obs[None]))[0]
    assert own == STAY
    # two agents in the top-left block: neither removal alone changes the action
    assert _brain(policy).think((10, 10), [a, b, d]) == ()
    # only B: the action is UP with or without it
    assert _brain(policy).think((10, 10), [b]) == ()


def test_selection_matches_brute_force_on_random_model():
    """Check S_i equals a direct comparison of o_i and o_{i,-j} actions (random weights)."""
    policy = Policy.untrained("gat_gs", seed=1, gain=8.0)
    rng = np.random.default_rng(3)
    gmap = GridMap(np.zeros((20, 20), dtype=np.uint8))
    found = 0
    for trial in range(60):
        goal = tuple(int(x) for x in rng.integers(0, 20, size=2))
        offsets = {(int(r), int(c)) for r, c in rng.integers(-3, 4, size=(6, 2))} - {(0, 0)}
        seen = [(k + 1, r, c) for k, (r, c) in enumerate(sorted(offsets))]
        brain = AgentBrain(policy, gmap, goal)
        if goal == (10, 10):
            continue
        requests = brain.think((10, 10), seen)
        own = policy.skip_actions(policy.embed(brain.obs[None]))[0]
        expect = []
        for j, dr, dc in brain.candidates:
            cf = counterfactual_observations(brain.obs, [(j, dr, dc)], (7, 7))
            if policy.skip_actions(policy.embed(cf))[0] != own:
                expect.append(j)
        assert requests == tuple(expect)
        found += len(requests)
    assert found > 0


def test_gat_g_selects_every_fov_neighbour():
    """Check GAT-G requests every agent in its FOV, GNN those within comm_range."""
    gmap = GridMap(np.zeros((20, 20), dtype=np.uint8))
    seen = [(4, 3, 3), (2, -1, 0), (9, 0, -3), (5, -3, 2)]
    brain = AgentBrain(Policy.untrained("gat_g", seed=0), gmap, (0, 0))
    assert brain.think((10, 10), seen) == (2, 4, 5, 9)
    assert brain.transfers == 4
    gnn = AgentBrain(Policy.untrained("gnn", seed=0), gmap, (0, 0))
    assert gnn.think((10, 10), seen) == (2, 9)
    assert gnn.transfers == 3 * 2


def test_gat_gq_selects_the_quadrant_candidates_without_counterfactuals():
    """Check GAT-GQ requests every neighbour in Q'_i and evaluates no o_{i,-j}."""
    gmap = GridMap(np.zeros((20, 20), dtype=np.uint8))
    # from (10, 10) the static path to (3, 5) goes up first: Q' = Q1 | Q2, the
    # rows dr <= 0 (the agent's own row on both axes' sides included)
    seen = [(4, 3, 3), (2, -1, 0), (9, 0, -3), (5, -3, 2), (7, 2, -1), (3, 1, 0)]
    brain = AgentBrain(Policy.untrained("gat_gq", seed=0, gain=8.0), gmap, (3, 5))
    assert brain.think((10, 10), seen) == (2, 5, 9)
    assert brain.candidates == []
    assert brain.transfers == 3


def test_agent_at_goal_requests_nothing():
    """Check an agent at its goal stays and selects nobody."""
    gmap = GridMap(np.zeros((20, 20), dtype=np.uint8))
    brain = AgentBrain(Policy.untrained("gat_g", seed=0), gmap, (10, 10))
    assert brain.think((10, 10), [(1, 0, 1)]) == ()
    assert brain.decide({}) == STAY


@pytest.mark.parametrize("bad", [{"gat": {"heads": 3}},
                                 {"cnn": {"channels": [8, 8]}}])
def test_variant_config_errors(bad):
    """Check inconsistent sizes are rejected when the variant is loaded."""
    with pytest.raises(ValueError):
        load_variant("gat_gs", {"model": bad})
