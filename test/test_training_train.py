"""Training: the loss falls, resumption is exact, the online expert adds what it should,
checkpoints carry their metadata and fail clearly, training selection matches the planner."""

import copy
import json
import shutil

import numpy as np
import pytest
import torch

from gatgs_ros.cli.main import main as gatgs
from gatgs_ros.core.grid import STAY
from gatgs_ros.policy.api import Planner, Policy
from gatgs_ros.policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from gatgs_ros.policy.model import build_net
from gatgs_ros.policy.observation import AGENTS, half_widths
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.settings import (
    dataset_config, expert_settings, load_variant, sim_settings, train_config,
)
from gatgs_ros.policy.selection import request_set
from gatgs_ros.training import online_expert as oe
from gatgs_ros.training import symmetry
from gatgs_ros.training.samples import make_batch, needed_rows, training_variant
from gatgs_ros.training.train import (
    TrainingData, dataset_loss, selection_loss, selection_targets, train, validation_cases,
)

QUICK = {"progress": False}

SIM = sim_settings()
ECBS = expert_settings().ecbs


def _train(variant, data, out, overrides=None, **kwargs):
    """Train ``variant`` with the quick preset and ``overrides``, default sim settings, quietly."""
    kwargs.setdefault("log", lambda m: None)
    return train(variant, data, out, train_config("quick", overrides), SIM, **kwargs)


@pytest.fixture(scope="module")
def quick_run(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "gat_gs"
    result = _train("gat_gs", data_dir, out, QUICK)
    return out, result


def test_one_quick_epoch_lowers_the_loss(data_dir, tmp_path):
    cfg = train_config("quick")
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), int(cfg["seed"]))
    before = dataset_loss(net, data.samples, int(cfg["batch_team_steps"]))
    _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "epochs": 1})
    trained, _ = load_checkpoint(tmp_path / "r" / "last.pt", "gat_gs")
    after = dataset_loss(trained, data.samples, int(cfg["batch_team_steps"]))
    assert after < before


def test_skip_loss_trains_the_temporary_actions(data_dir, tmp_path):
    """Check skip_loss_weight > 0 fits the aggregation-skipped MLP better than the paper loss."""
    cfg = train_config("quick")
    data = TrainingData(data_dir, "gat_gs")
    losses = {}
    for weight in (0.0, 1.0):
        out = tmp_path / f"w{weight}"
        _train("gat_gs", data_dir, out, {**QUICK, "epochs": 1, "skip_loss_weight": weight})
        net, _ = load_checkpoint(out / "last.pt", "gat_gs")
        losses[weight] = dataset_loss(net, data.samples, int(cfg["batch_team_steps"]),
                                      skip=True)
    assert losses[1.0] < losses[0.0]


def test_candidate_request_sets_hear_every_quadrant_agent(data_dir):
    """Check request_sets "candidates" batches every N'_i, "selection" a subset of it."""
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), 3)
    steps = np.arange(len(data.samples))
    f = data.samples.frozen()
    candidates = int((f["lists"][steps] >= 0).sum())
    everyone = make_batch(data.samples, steps, net, select=False)
    selected = make_batch(data.samples, steps, net)
    assert everyone.requests == candidates > 0
    assert selected.requests < everyone.requests
    for row_all, row_sel in zip(everyone.neighbours.tolist(), selected.neighbours.tolist()):
        assert {j for j in row_sel if j >= 0} <= {j for j in row_all if j >= 0}


@pytest.mark.parametrize("together", [False, True])
def test_counterfactual_rows_blank_exactly_the_candidate_they_name(data_dir, together):
    """Each ``o_{i,-j}`` is ``o_i`` with only ``j``'s cell (from the expert positions) cleared.

    ``together``: the case's team steps in one batch of the needed agents only,
    so the rows must also find their owners among the rows kept.
    """
    data = TrainingData(data_dir, "gat_gs")
    ec = data.train_cases[0]
    m = ec.case.num_agents
    rh, rw = half_widths(data.variant.fov)
    net = build_net(data.variant.architecture(), 3)
    steps = range(ec.actions.shape[0])
    batches = ([(np.array(list(steps)), True)] if together
               else [(np.array([t]), False) for t in steps])
    rows = 0
    for ts, needed in batches:
        batch = make_batch(data.samples, ts, net, select=False, needed_only=needed,
                           counterfactuals=True)
        team_row = (needed_rows(torch.from_numpy(data.samples.frozen()["decide"][ts].ravel()),
                                make_batch(data.samples, ts, net, select=False).neighbours, 1)
                    if needed else torch.arange(len(batch.obs)))
        for cf, i, slot in zip(batch.cf_obs, batch.cf_owner.tolist(), batch.cf_slot.tolist()):
            q, a = divmod(int(team_row[i]), m)
            pos = ec.paths[int(ts[q])]
            j = int(team_row[int(batch.neighbours[i, slot])]) - q * m
            r, c = rh + pos[j][0] - pos[a][0], rw + pos[j][1] - pos[a][1]
            want = batch.obs[i].clone()
            assert want[AGENTS, r, c] == 1
            want[AGENTS, r, c] = 0
            assert torch.equal(cf, want)
            rows += 1
        assert len(batch.cf_obs) == int((batch.neighbours[batch.decide] >= 0).sum())
    assert rows > 0


def test_selection_targets_are_the_actions_without_each_candidate(data_dir):
    """A candidate matters where the net's aggregation without it picks another action.

    The reference drops one candidate at a time from the whole batch's graph (the
    CNN features do not depend on the graph, so they are computed once).
    """
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), 3, gain=8.0).eval()
    batch = make_batch(data.samples, np.arange(len(data.samples)), net, select=False,
                       counterfactuals=True)
    with torch.no_grad():
        feats = net.cnn(batch.obs)
        logits = net.aggregate_logits(feats, batch.neighbours)
        got = selection_targets(net, feats, logits, batch).tolist()
        want = []
        for i, slot in zip(batch.cf_owner.tolist(), batch.cf_slot.tolist()):
            neigh = batch.neighbours.clone()
            neigh[i, slot] = -1
            want.append(bool(net.aggregate_logits(feats, neigh)[i].argmax()
                             != logits[i].argmax()))
    assert got == want and any(want) and not all(want)


def test_the_selection_loss_teaches_the_temporary_actions_whom_to_ask(data_dir):
    """Minimising it makes Eq. 2's test (arg-maxes differ) tell the candidates that matter.

    Scored by balanced accuracy (the mean of the share asked among those that
    matter and the share left out among the rest), so asking everyone scores 0.5.
    """
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), 3, gain=8.0)
    batch = make_batch(data.samples, np.arange(len(data.samples)), net, select=False,
                       counterfactuals=True)
    opt = torch.optim.Adam(net.mlp.parameters(), lr=1e-2)

    def score():
        with torch.no_grad():
            net.eval()
            feats = net.cnn(batch.obs)
            matters = selection_targets(net, feats, net.aggregate_logits(feats, batch.neighbours),
                                        batch)
            asks = (net.skip_logits(feats[batch.cf_owner]).argmax(1)
                    != net.skip_logits(net.cnn(batch.cf_obs)).argmax(1))
            net.train()
            right = (asks == matters).float()
            return float(right[matters].mean() + right[~matters].mean()) / 2, matters
    before, matters = score()
    for _ in range(60):
        feats, cf = net.cnn(torch.cat([batch.obs, batch.cf_obs])).split(
            [len(batch.obs), len(batch.cf_obs)])
        loss = selection_loss(net, feats, cf, net.aggregate_logits(feats, batch.neighbours),
                              batch, 0.9)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after, _ = score()
    assert matters.any() and after > max(before, 0.5)


@pytest.mark.parametrize("variant", ["gat_gs", "gnn"])
def test_batches_of_the_needed_agents_give_every_deciding_agent_its_logits(data_dir, variant):
    """Leaving out agents nobody deciding hears (GNN: over its relays) changes no logit."""
    data = TrainingData(data_dir, variant)
    net = build_net(data.variant.architecture(), 3, gain=8.0).eval()
    steps = np.arange(len(data.samples))
    full = make_batch(data.samples, steps, net)
    lean = make_batch(data.samples, steps, net, needed_only=True)
    with torch.no_grad():
        want = net(full.obs, full.neighbours)[full.decide]
        got = net(lean.obs, lean.neighbours)[lean.decide]
    assert len(lean.obs) < len(full.obs)
    assert torch.equal(lean.target[lean.decide], full.target[full.decide])
    assert torch.allclose(got, want, atol=1e-5)


def test_the_selection_pass_cnn_is_the_eval_cnn(data_dir):
    """BatchNorm folded into the convolutions: the eval-mode features, trained statistics."""
    net = build_net(load_variant("gat_gs").architecture(), 5)
    with torch.no_grad():
        for bn in (m for m in net.cnn.modules() if isinstance(m, torch.nn.BatchNorm2d)):
            bn.running_mean.uniform_(-0.5, 0.5)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.2, 0.2)
    obs = TrainingData(data_dir, "gat_gs").samples.frozen()["obs"][:20]
    x = torch.from_numpy(obs.reshape((-1,) + obs.shape[2:])).float()
    with torch.no_grad():
        want = net.cnn.eval()(x)
        got = net.cnn.folded_forward(x)
    assert torch.allclose(got, want, atol=1e-5) and want.abs().max() > 0.1


def test_samples_built_in_worker_processes_are_the_same_in_the_same_order(data_dir):
    one = TrainingData(data_dir, "gat_gs", workers=1)
    two = TrainingData(data_dir, "gat_gs", workers=2)
    a, b = one.samples.frozen(), two.samples.frozen()
    assert a.keys() == b.keys() and len(one.samples) == len(two.samples) > 0
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert one.trajectories == two.trajectories == len(one.train_cases)


def test_bad_request_sets_and_skip_loss_are_clear_errors(data_dir, tmp_path):
    with pytest.raises(ValueError, match="batch_agents must be one of"):
        _train("gat_gs", data_dir, tmp_path / "b", {**QUICK, "batch_agents": "most"})
    with pytest.raises(ValueError, match="request_sets must be one of"):
        _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "request_sets": "all"})
    with pytest.raises(ValueError, match="skip_loss_weight needs a GAT variant"):
        _train("magat_b", data_dir, tmp_path / "r", {**QUICK, "skip_loss_weight": 1.0})
    with pytest.raises(ValueError, match="selection_loss_weight needs a variant with the "
                       "request-reply selection"):
        _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "selection_loss_weight": 1})
    with pytest.raises(ValueError, match="selection_loss_weight needs a variant"):
        _train("gat_g", data_dir, tmp_path / "r",
               {**QUICK, "selection_loss_weight": 1, "request_sets": "candidates"})
    with pytest.raises(ValueError, match="selection_positive_share must lie between 0 and 1"):
        _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "selection_positive_share": 1.0})
    with pytest.raises(ValueError, match="device must be cpu or cuda"):
        _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "device": "abacus"})
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device here"):
            _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "device": "cuda"})
    assert not (tmp_path / "r").exists()


def test_resume_continues_exactly(data_dir, quick_run, tmp_path):
    out, result = quick_run
    assert result["status"] == "finished" and result["epoch"] == 2
    _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "epochs": 1})
    with pytest.raises(ValueError, match="--resume"):
        _train("gat_gs", data_dir, tmp_path / "r", QUICK)
    with pytest.raises(ValueError, match="another training"):
        _train("gat_g", data_dir, tmp_path / "r", QUICK, resume=True)
    resumed = _train("gat_gs", data_dir, tmp_path / "r", QUICK, resume=True)
    assert resumed["epoch"] == 2 and resumed["team_steps"] == result["team_steps"]
    a = torch.load(out / "state.pt", weights_only=False)
    b = torch.load(tmp_path / "r" / "state.pt", weights_only=False)
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    assert a["additions"] == b["additions"] and a["epoch"] == b["epoch"] == 2
    assert (out / "log.csv").read_text().count("\n") == 3
    assert (out / "log.png").stat().st_size > 0


def test_a_run_stopped_by_its_budget_resumes_elsewhere_bit_exactly(data_dir, quick_run,
                                                                   tmp_path):
    """Stop on the time budget, move the run folder, regenerate the dataset, resume there."""
    from gatgs_ros.training import dataset as ds

    out, result = quick_run
    first = tmp_path / "machine_a" / "run"
    stopped = _train("gat_gs", data_dir, first, {**QUICK, "time_budget_min": 1e-9})
    assert stopped["status"] == "time_budget" and stopped["epoch"] == 1
    moved = tmp_path / "machine_b" / "run"
    shutil.copytree(first, moved)
    shutil.rmtree(first)
    data_b = tmp_path / "machine_b" / "data"
    ds.generate(data_b, dataset_config("quick", {"maps": 4, "cases_per_map": 3}), ECBS,
                workers=1, progress=False)
    resumed = _train("gat_gs", data_b, moved, QUICK, resume=True)
    assert resumed["status"] == "finished" and resumed["epoch"] == 2
    a = torch.load(out / "state.pt", weights_only=False)
    b = torch.load(moved / "state.pt", weights_only=False)
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for key in ("exp_avg", "exp_avg_sq"):
        for k, state in a["optimizer"]["state"].items():
            assert torch.equal(state[key], b["optimizer"]["state"][k][key])


def test_a_resume_on_other_expert_solutions_is_refused(data_dir, tmp_path):
    """Check a run refuses data whose solves differ (one case a limit ended), and that a
    run from before the digest resumes and records it."""
    from gatgs_ros.training import dataset as ds

    data = tmp_path / "data"
    shutil.copytree(data_dir, data)
    out = tmp_path / "run"
    _train("gat_gs", data, out, {**QUICK, "epochs": 1})
    # The same dataset made elsewhere, where one training case ran out of time.
    shard = next(ds.iter_shards(data, "train"))
    path = data / ds.MAPS_DIR / ds.SHARD_FORMAT.format(index=shard.index)
    with np.load(path) as z:
        arrays = dict(z)
    solved = [k for k, s in enumerate(arrays["status"]) if s == ds.SOLVED]
    arrays["status"] = arrays["status"].astype(object)
    arrays["status"][solved[0]] = "time_limit"
    arrays["status"] = arrays["status"].astype(str)
    np.savez_compressed(path, **arrays)
    assert ds.summarize(data)["train"]["solved"] == ds.summarize(data_dir)["train"]["solved"] - 1
    with pytest.raises(ValueError, match="expert solutions in .* are not those"):
        _train("gat_gs", data, out, QUICK, resume=True)
    ident = json.loads((out / "run.json").read_text())
    del ident["solutions_sha256"]
    (out / "run.json").write_text(json.dumps(ident))
    done = _train("gat_gs", data, out, {**QUICK, "epochs": 2}, resume=True)
    assert done["epoch"] == 2
    recorded = json.loads((out / "run.json").read_text())["solutions_sha256"]
    assert recorded == ds.solutions_digest(data) != ds.solutions_digest(data_dir)


def test_a_run_from_before_newer_keys_resumes_with_their_old_settings(data_dir, tmp_path):
    """A run.json without the keys added since is read with the settings it was made with."""
    from gatgs_ros.training.train import LEGACY_DEFAULTS

    out = tmp_path / "old"
    _train("gat_gs", data_dir, out, {**QUICK, "epochs": 1, **LEGACY_DEFAULTS})
    ident = json.loads((out / "run.json").read_text())
    assert ident.pop("validation_pick") == "spread"
    for key in LEGACY_DEFAULTS:
        del ident["config"][key]
    (out / "run.json").write_text(json.dumps(ident))
    with pytest.raises(ValueError, match="config.batch_agents differ"):
        _train("gat_gs", data_dir, out, QUICK, resume=True)
    done = _train("gat_gs", data_dir, out, {**QUICK, "batch_agents": "all"}, resume=True)
    assert done["epoch"] == 2
    # It keeps the pick of the runs made before the key (the first cases), recorded now.
    assert json.loads((out / "run.json").read_text())["validation_pick"] == "first"


def test_validation_cases_are_the_first_or_spread_over_all():
    cases = [f"case {k}" for k in range(10)]
    assert validation_cases(cases, 4, "first") == cases[:4]
    assert validation_cases(cases, 4, "spread") == ["case 0", "case 3", "case 6", "case 9"]
    assert validation_cases(cases, 1, "spread") == ["case 0"]
    assert validation_cases(cases, 12, "spread") == cases
    assert len(set(validation_cases(list(range(4500)), 100, "spread"))) == 100


def _learned(net):
    """The trained parameters (BatchNorm running statistics move without a gradient)."""
    return {k: t for k, t in net.state_dict().items()
            if "running" not in k and "num_batches" not in k}


def test_init_from_starts_at_the_checkpoint_weights(data_dir, quick_run, tmp_path):
    """Check a warm start begins at the given weights, a cold one elsewhere."""
    start, _ = load_checkpoint(quick_run[0] / "best.pt", "gat_gs")
    nearly_frozen = {**QUICK, "epochs": 1, "lr": 1e-12}
    runs = {}
    for name, init in (("warm", quick_run[0] / "best.pt"), ("cold", None)):
        _train("gat_gs", data_dir, tmp_path / name,
               {**nearly_frozen, "init_from": init and str(init)})
        runs[name] = _learned(load_checkpoint(tmp_path / name / "last.pt", "gat_gs")[0])
    for key, value in _learned(start).items():
        assert torch.allclose(runs["warm"][key], value, atol=1e-9), key
    assert any(not torch.allclose(runs["cold"][k], v, atol=1e-3)
               for k, v in _learned(start).items())


def test_init_from_a_mismatched_or_changed_checkpoint_is_a_clear_error(data_dir, quick_run,
                                                                       tmp_path):
    gnn = save_checkpoint(tmp_path / "gnn.pt",
                          build_net(load_variant("gnn").architecture(), 0), "gnn")
    with pytest.raises(ValueError, match="--init-from: .*does not fit variant gat_gs"):
        _train("gat_gs", data_dir, tmp_path / "r", {**QUICK, "init_from": str(gnn)})
    with pytest.raises(ValueError, match="--init-from: checkpoint not found"):
        _train("gat_gs", data_dir, tmp_path / "r",
               {**QUICK, "init_from": str(tmp_path / "nope.pt")})
    assert not (tmp_path / "r").exists()
    init = tmp_path / "init.pt"
    init.write_bytes((quick_run[0] / "best.pt").read_bytes())
    opts = {**QUICK, "epochs": 1, "init_from": str(init)}
    _train("gat_gs", data_dir, tmp_path / "r", opts)
    init.write_bytes((quick_run[0] / "last.pt").read_bytes())
    with pytest.raises(ValueError, match="another training .*init_from_sha256"):
        _train("gat_gs", data_dir, tmp_path / "r", {**opts, "epochs": 2}, resume=True)


def test_checkpoint_holds_configs_dataset_and_validation(quick_run):
    out, result = quick_run
    net, data = load_checkpoint(out / "best.pt", "gat_gs")
    meta = data["meta"]
    assert meta["training"]["preset"] == "quick" and meta["training"]["lr"] > 0
    assert meta["dataset"]["summary"]["train"]["solved"] > 0
    assert meta["validation"] == result["best"]
    assert data["architecture"]["model"]["cnn"]["features"] == 64
    Policy.load(out / "best.pt", "gat_gs_nos")  # shares the weights
    with pytest.raises(CheckpointError, match="does not fit variant gnn"):
        load_checkpoint(out / "best.pt", "gnn")


def test_corrupt_and_missing_checkpoints_are_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "bad.pt")


def test_validation_matches_the_simulator_through_the_policy_api(data_dir, quick_run):
    out, _ = quick_run
    _, data = load_checkpoint(out / "best.pt")
    val = data["meta"]["validation"]
    pick = json.loads((out / "run.json").read_text())["validation_pick"]
    cases = validation_cases(TrainingData(data_dir, "gat_gs").val_cases, val["cases"], pick)
    policy = Policy.load(out / "best.pt", training_variant("gat_gs"))
    wins = {shield: sum(simulate(c.case, policy, expert=c.reference(),
                                 settings=SIM.with_shielding({"shield": shield})).success
                        for c in cases) / len(cases)
            for shield in ("idle", "pibt")}
    assert wins["idle"] == val["success"]  # training validates under the paper's shield
    assert oe.validate(policy, cases, SIM, shield="pibt")["success"] == wins["pibt"]


def test_training_selection_is_the_planners(data_dir):
    """``S_i`` of a batch (one team step, or the whole case at once) is what the planner asks."""
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), 3, gain=8.0).eval()
    policy = Policy(copy.deepcopy(net), data.variant)
    ec = data.train_cases[0]
    planner = Planner(policy, ec.case.gmap, ec.case.goals, SIM.shielding)
    f = data.samples.frozen()
    m = ec.case.num_agents
    steps = ec.actions.shape[0]
    whole = make_batch(data.samples, np.arange(steps), net).neighbours
    asked = 0
    for t in range(steps):
        step = planner.step(ec.paths[t].tolist())
        batch = make_batch(data.samples, np.array([t]), net)
        sets = [tuple(int(j) for j in row if j >= 0) for row in batch.neighbours.tolist()]
        assert sets == [tuple(r) for r in step.requests], t
        assert [tuple(int(j) - t * m for j in row if j >= 0)
                for row in whole[t * m:(t + 1) * m].tolist()] == sets
        assert np.array_equal(f["obs"][t], np.stack([b.obs for b in planner.brains]))
        assert f["decide"][t].tolist() == [b.deciding for b in planner.brains]
        assert len(sets) == m
        asked += sum(map(len, sets))
    # The net asks some of its candidates, not all: the test can tell a wrong filter.
    assert 0 < asked < int((f["lists"][:steps] >= 0).sum())


def test_a_turned_batch_selects_on_the_turned_pictures(data_dir):
    """With symmetries, Eq. 2 runs on each team step's turned own and counterfactual pictures."""
    data = TrainingData(data_dir, "gat_gs")
    net = build_net(data.variant.architecture(), 3, gain=8.0).eval()
    f = data.samples.frozen()
    steps = np.arange(min(16, len(data.samples)))
    turns = np.arange(len(steps)) % 8
    m = f["obs"].shape[1]
    got = make_batch(data.samples, steps, net, turns=turns).neighbours
    asked = 0
    for q, (n, k) in enumerate(zip(steps, turns)):
        for i in range(m):
            cands = [int(j) for j in f["lists"][n, i] if j >= 0]
            want = ()
            if f["cf_start"][n, i] >= 0:
                s = int(f["cf_start"][n, i])
                pics = np.concatenate([f["obs"][n, i][None], f["cf_obs"][s:s + len(cands)]])
                x = torch.from_numpy(symmetry.transform(pics, int(k)).copy()).float()
                with torch.no_grad():
                    actions = net.skip_logits(net.cnn(x)).argmax(1).tolist()
                want = request_set(actions[0], actions[1:], [(j, 0, 0) for j in cands])
            row = got[q * m + i]
            assert tuple(int(j) - q * m for j in row if j >= 0) == want, (q, i)
            asked += len(want)
    assert asked > 0


def _always_stay(variant):
    net = build_net(variant.architecture(), 0)
    last = net.mlp.layers[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        last.bias[STAY] = 10.0
    return Policy(net.eval(), variant)


def test_online_expert_adds_every_failed_case_from_its_stuck_state(data_dir):
    data = TrainingData(data_dir, "gat_gs")
    cfg = train_config("quick")["online_expert"]
    cases = data.train_cases[:4]
    report = oe.run_check(_always_stay(data.variant), cases, cfg, SIM)
    assert (report.checked, report.failed, report.succeeded) == (4, 4, 0)
    assert len(report.added) == 4 and all(t.why == oe.FAILED for t in report.added)
    for ec, traj in zip(cases, report.added):
        # nobody ever moves, so the stuck state is the start
        assert [tuple(c) for c in traj.paths[0].tolist()] == list(ec.case.starts)
        assert [tuple(c) for c in traj.paths[-1].tolist()] == list(ec.case.goals)
    before = len(data.samples)
    for traj in report.added:
        data.add(traj)
    assert len(data.samples) == before + sum(t.actions.shape[0] for t in report.added)


def test_online_expert_re_adds_deviating_successes(data_dir, monkeypatch):
    data = TrainingData(data_dir, "gat_gs")
    cfg = train_config("quick")["online_expert"]

    class Fake:
        success, flowtime_variation = True, 0.0

    fvs = iter([cfg["deviation_ratio"] * 2, cfg["deviation_ratio"] / 2])

    def fake_simulate(*args, **kwargs):
        ep = Fake()
        ep.flowtime_variation = next(fvs)
        return ep

    monkeypatch.setattr(oe, "simulate", fake_simulate)
    report = oe.run_check(None, data.train_cases[:2], cfg, SIM)
    assert (report.succeeded, report.deviated, len(report.added)) == (2, 1, 1)
    assert report.added[0].why == oe.DEVIATED
    assert np.array_equal(report.added[0].paths, data.train_cases[0].paths)


def test_stuck_state_is_where_the_team_stops():
    moving = [[(0, 0), (0, 1), (0, 2)], [(5, 5), (5, 5), (5, 5)]]
    assert oe.stuck_state(moving, 2) == [(0, 2), (5, 5)]
    stuck = [[(0, 0), (0, 1), (0, 1), (0, 1), (0, 2)], [(1, 1)] * 5]
    assert oe.stuck_state(stuck, 2) == [(0, 1), (1, 1)]


def test_cli_rejects_shared_weights_and_unknown_variants(data_dir, tmp_path, capsys):
    assert gatgs(["train", "--variant", "gat_gs_nos", "--data", str(data_dir),
                  "--out", str(tmp_path / "x")]) == 2
    assert "train --variant gat_gs" in capsys.readouterr().err
    assert gatgs(["train", "--variant", "nope", "--data", str(data_dir),
                  "--out", str(tmp_path / "y")]) == 2
