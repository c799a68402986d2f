"""The network and its exact, batch-invariant inference engine."""

import copy
import math

import numpy as np
import pytest
import torch

from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.exact import UnsupportedModelError
from gatgs_ros.policy.exact_engine import ExactEngine
from gatgs_ros.policy.exact_math import exp_det, sigmoid_det
from gatgs_ros.policy.model import cnn_sizes, dense_conv, dense_taps
from gatgs_ros.settings import load_variant

torch.set_num_threads(1)


def _obs(n, seed=0, fov=(7, 7)):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 4, *fov, generator=g) < 0.3).double()


def _lively(variant, seed=2):
    """Return a random policy with non-trivial BatchNorm statistics."""
    policy = Policy.untrained(variant, seed=seed, gain=4.0)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in policy.net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.3)
                m.running_var.copy_(torch.rand(m.num_features, generator=g) * 1.5 + 0.3)
                m.weight.copy_(torch.randn(m.num_features, generator=g) * 0.3 + 1)
                m.bias.copy_(torch.randn(m.num_features, generator=g) * 0.3)
    return Policy(policy.net, policy.variant)


def test_cnn_sizes_survive_three_pools():
    """Check padding 1 and ceil-mode pooling take 7x7 down to 1x1 in three modules."""
    assert cnn_sizes(load_variant("gat_gs").model) == [(4, 4), (2, 2), (1, 1)]
    with pytest.raises(ValueError):
        cnn_sizes(load_variant("gat_gs", {"model": {"cnn": {"padding": 0}}}).model)


@pytest.mark.parametrize("size,padding,stride", [
    ((2, 2), 1, 1), ((3, 3), 1, 1), ((1, 3), 1, 1), ((3, 3), 0, 1), ((3, 3), 1, 2)])
def test_a_tiny_input_convolves_as_one_matrix_product(size, padding, stride):
    """``dense_conv`` gives conv2d's values and gradients; larger inputs keep conv2d."""
    conv = torch.nn.Conv2d(8, 6, 3, stride, padding)
    taps = dense_taps(size, conv)
    assert taps is not None
    x = torch.randn(5, 8, *size).contiguous(memory_format=torch.channels_last)
    got_x, want_x = x.clone().requires_grad_(), x.clone().requires_grad_()
    got = dense_conv(got_x, conv.weight, conv.bias, taps)
    want = torch.nn.functional.conv2d(want_x, conv.weight, conv.bias, stride, padding)
    assert got.shape == want.shape and torch.allclose(got, want, atol=1e-5)
    g = torch.randn_like(want)
    grads = torch.autograd.grad(got, (got_x, conv.weight, conv.bias), g)
    wants = torch.autograd.grad(want, (want_x, conv.weight, conv.bias), g)
    for a, b in zip(grads, wants):
        assert torch.allclose(a, b, atol=1e-4)
    assert dense_taps((4, 4), conv) is None


@pytest.mark.parametrize("train", [True, False])
def test_the_cnn_computes_conv_bn_relu_pool_blocks(train):
    """The CNN pools before its ReLU and convolves its 2x2 block as a product: same function.

    Compared with its own modules run in the paper's order (``nn.Sequential``),
    values and gradients, with BatchNorm's batch statistics and with running ones.
    """
    net = _lively("gat_gs").net.float().train(train)
    cnn = net.cnn
    assert [t is not None for t in cnn.taps] == [False, False, True]
    x = _obs(40).float()
    got = cnn(x)
    want_net = copy.deepcopy(net)
    want = torch.relu(want_net.cnn.fc(want_net.cnn.blocks(x).flatten(1)))
    assert torch.allclose(got, want, atol=1e-5) and want.abs().max() > 0.1
    got.square().sum().backward()
    want.square().sum().backward()
    scale = max(float(b.grad.abs().max()) for b in want_net.cnn.parameters())
    for (name, a), b in zip(cnn.named_parameters(), want_net.cnn.parameters()):
        assert (a.grad - b.grad).abs().max() <= 1e-5 * scale, name


def test_gat_dimensions_make_skip_defined():
    """Check K x H' = H so the MLP takes the CNN feature when aggregation is skipped."""
    p = Policy.untrained("gat_gs", seed=0)
    feats = p.embed(_obs(3))
    assert feats.shape == (3, 64)
    assert p.engine.skip_logits(feats).shape == (3, 5)


@pytest.mark.parametrize("exact", [False, True])
def test_attention_sums_to_one_and_ignores_unselected(exact):
    """Check alpha sums to one over S_i plus self and agents outside S_i change nothing."""
    p = _lively("gat_gs")
    feats = torch.from_numpy(p.embed(_obs(6)))
    own, neigh = feats[:2], feats[2:].reshape(2, 2, -1).clone()
    mask = torch.tensor([[True, False], [True, True]])

    def run():
        if exact:
            out, alpha = p.engine.aggregate(own, neigh, mask, return_attention=True)
            return torch.from_numpy(out), torch.from_numpy(alpha)
        with torch.no_grad():
            out, alpha = p.net.aggregator(own.float(), neigh.float(), mask,
                                          return_attention=True)
        return out.double(), alpha.double()

    out, alpha = run()
    assert alpha.shape == (2, 4, 3)
    assert torch.allclose(alpha.sum(-1), torch.ones(2, 4, dtype=torch.float64), atol=1e-6)
    assert (alpha[0, :, 2] == 0).all() and (alpha[1] > 0).all()
    neigh[0, 1] = torch.rand(64, dtype=torch.float64) * 100  # not in S_0
    again, _ = run()
    assert torch.equal(again[0], out[0]) if exact else torch.allclose(again[0], out[0])


@pytest.mark.parametrize("variant", ["gat_gs", "gnn", "magat_b"])
def test_exact_engine_matches_float_net(variant):
    """Check the engine computes the net's function about as closely as float32 does.

    Reference: the same net in float64.  The engine's block-floating-point
    rounding (~20 significant bits per input vector) may err a few times more
    than float32 inference; decisions agree.
    """
    p = _lively(variant)
    obs = _obs(80, seed=1)
    nbr = torch.randint(-1, 80, (80, 4), generator=torch.Generator().manual_seed(5))
    net64 = copy.deepcopy(p.net).double()
    with torch.no_grad():
        ref_feats, ref = net64.cnn(obs), net64(obs, nbr)
        f32_feats = p.net.cnn(obs.float()).double()
        f32 = p.net(obs.float(), nbr).double()
    feats = p.embed(obs)
    mask, idx = (nbr >= 0).numpy(), nbr.clamp(min=0).numpy()
    if variant == "gnn":
        taps = [feats]
        for _ in range(p.engine.taps):
            taps.append(p.engine.shift(taps[-1][idx], mask))
        logits = p.engine.logits(p.engine.graph_filter(taps))
    else:
        logits = p.engine.logits(p.engine.aggregate(feats, feats[idx], mask))
    feats, logits = torch.from_numpy(feats), torch.from_numpy(logits)

    def close(got, f32_got, want):
        err, f32_err = (got - want).abs().max(), (f32_got - want).abs().max()
        assert err < 10 * max(f32_err, 1e-7 * want.abs().max()), (err, f32_err)

    close(feats, f32_feats, ref_feats)
    close(logits, f32, ref)
    assert torch.equal(logits.argmax(1), ref.argmax(1))


@pytest.mark.parametrize("variant", ["gat_gs", "gnn", "magat_b"])
def test_engine_is_batch_invariant(variant):
    """Check one sample alone and inside any batch gives bit-identical results."""
    p = _lively(variant)
    obs = _obs(40, seed=2)
    full = p.embed(obs)
    assert np.array_equal(full, full.astype(np.float32))  # features are exact float32
    for n in (1, 2, 7):
        parts = np.concatenate([p.embed(obs[i:i + n]) for i in range(0, 40, n)])
        assert np.array_equal(parts, full)
    nbr = torch.randint(-1, 40, (40, 5), generator=torch.Generator().manual_seed(1)).numpy()
    mask, idx = nbr >= 0, np.maximum(nbr, 0)
    eng = p.engine
    for q in range(0, 40, 7):
        sel = idx[q][mask[q]]
        one = np.ones((1, len(sel)), dtype=bool)
        if variant == "gnn":
            alone = eng.shift(full[sel][None], one)[0]
            assert np.array_equal(alone, eng.shift(full[idx], mask)[q])
        else:
            # padding the slot list (a wider batch) must not change the bits either
            wide = np.concatenate([full[sel], np.zeros((3, 64))])[None]
            pad = np.concatenate([one, np.zeros((1, 3), dtype=bool)], 1)
            batch = eng.logits(eng.aggregate(full, full[idx], mask))[q]
            assert np.array_equal(eng.logits(eng.aggregate(full[q:q + 1], full[sel][None],
                                                           one))[0], batch)
            assert np.array_equal(eng.logits(eng.aggregate(full[q:q + 1], wide, pad))[0], batch)


def test_deterministic_exp_and_sigmoid_are_accurate():
    """Check the libm-free exp and sigmoid agree with torch's to ~1e-12."""
    x = np.linspace(-30, 0, 2001)
    assert np.allclose(exp_det(x), np.exp(x), rtol=1e-12, atol=0)
    z = np.linspace(-30, 30, 2001)
    assert np.allclose(sigmoid_det(z), 1 / (1 + np.exp(-z)), rtol=1e-12, atol=1e-300)
    assert exp_det(np.array([-1000.0]))[0] < math.exp(-49)


def _blocks(net):
    return net.cnn.blocks


@pytest.mark.parametrize("change, name", [
    (lambda n: _blocks(n).__setitem__(2, torch.nn.Tanh()), "cnn.blocks.2"),
    (lambda n: setattr(_blocks(n)[0], "dilation", (2, 2)), "cnn.blocks.0"),
    (lambda n: setattr(_blocks(n)[4], "padding_mode", "reflect"), "cnn.blocks.4"),
    (lambda n: setattr(_blocks(n)[0], "kernel_size", (3, 1)), "cnn.blocks.0"),
    (lambda n: setattr(_blocks(n)[1], "running_var", None), "cnn.blocks.1"),
    (lambda n: setattr(_blocks(n)[3], "stride", 1), "cnn.blocks.3"),
    (lambda n: setattr(_blocks(n)[7], "padding", 1), "cnn.blocks.7"),
    (lambda n: _blocks(n).append(torch.nn.Conv2d(64, 64, 1)), "cnn.blocks.12"),
    (lambda n: n.mlp.layers.append(torch.nn.Dropout()), "mlp.layers.2"),
    (lambda n: setattr(n.aggregator, "W", torch.nn.Linear(64, 64)), "aggregator.W"),
    (lambda n: setattr(n, "extra", torch.nn.Linear(2, 2)), "extra"),
    (lambda n: setattr(n.cnn, "fc", torch.nn.Linear(32, 64)), "cnn.fc"),
])
def test_the_engine_refuses_a_module_or_setting_it_does_not_run(change, name):
    """Check each unsupported block type or setting is one error naming the module."""
    net = copy.deepcopy(Policy.untrained("gat_gs", seed=0).net)
    change(net)
    with pytest.raises(UnsupportedModelError, match=name.replace(".", r"\.")):
        ExactEngine.from_net(net, load_variant("gat_gs").exact)


@pytest.mark.parametrize("ceil_mode, sizes", [(True, [(5, 5), (3, 3), (2, 2)]),
                                              (False, [(4, 4), (2, 2), (1, 1)])])
def test_the_engine_follows_pool_ceil_mode(ceil_mode, sizes):
    """Check both pooling modes on a 9x9 FOV: sizes, features and actions as the torch net."""
    variant = load_variant("gat_gs", {"model": {"observation": {"fov": [9, 9]},
                                                "cnn": {"pool_ceil_mode": ceil_mode}}})
    assert cnn_sizes(variant.model) == sizes
    p = _lively(variant)
    assert [b.pool_ceil_mode for _, b in p.engine.convs] == [ceil_mode] * 3
    obs = _obs(60, seed=3, fov=(9, 9))
    with torch.no_grad():
        net64 = copy.deepcopy(p.net).double()
        ref_feats = net64.cnn(obs)
        ref = net64.skip_logits(ref_feats)
    feats = torch.from_numpy(p.embed(obs))
    assert (feats - ref_feats).abs().max() < 1e-5 * ref_feats.abs().max()
    logits = torch.from_numpy(p.engine.skip_logits(feats.numpy()))
    assert torch.equal(logits.argmax(1), ref.argmax(1))
