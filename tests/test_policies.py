"""Networks: batched dropout sampling matches the naive method; ensemble members are independent."""

import torch

from dadagger.learner.policies import cnn, mlp
from scripts.bench import naive_samples


def _split_member(net, k):
    """Member k of an ensemble as a stand-alone single net (weights copied)."""
    single = (
        mlp(obs_dim=3, out_dim=2, hidden=[8, 8])
        if not net.image
        else cnn(obs_shape=(16, 16, 3), out_dim=2, hidden=[8], channels=[4, 4])
    )
    state = {}
    for name, value in net.state_dict().items():
        if name.startswith("obs_"):
            state[name] = value
        elif value.shape[0] == net.members:
            state[name] = value[k : k + 1]
        else:  # conv weights/bias are concatenated along the output channels
            per = value.shape[0] // net.members
            state[name] = value[k * per : (k + 1) * per]
    single.load_state_dict(state)
    return single.eval()


def test_ensemble_members_equal_separate_nets():
    torch.manual_seed(0)
    for net, obs in [
        (mlp(obs_dim=3, out_dim=2, hidden=[8, 8], members=4), torch.randn(5, 3)),
        (
            cnn(obs_shape=(16, 16, 3), out_dim=2, hidden=[8], members=3, channels=[4, 4]),
            torch.randint(0, 255, (5, 16, 16, 3), dtype=torch.uint8),
        ),
    ]:
        out = net.eval()(obs)
        for k in range(net.members):
            assert torch.allclose(out[k], _split_member(net, k)(obs)[0], atol=1e-5)
        assert not torch.allclose(out[0], out[1])


def _var_scores(samples):
    return samples.var(dim=0).sum(dim=-1)


def test_batched_dropout_sampling_agrees_in_distribution_with_naive():
    torch.manual_seed(0)
    for net, obs in [
        (mlp(obs_dim=6, out_dim=3, hidden=[64, 64], dropout=0.3), torch.randn(200, 6)),
        (
            cnn(obs_shape=(24, 24, 3), out_dim=4, hidden=[32], dropout=0.5, channels=[8, 8]),
            torch.randint(0, 255, (200, 24, 24, 3), dtype=torch.uint8),
        ),
    ]:
        with torch.no_grad():
            ours = torch.stack([_var_scores(net.train().sample(obs, 25)) for _ in range(6)]).mean(0)
            naive = torch.stack([_var_scores(naive_samples(net, obs, 25)) for _ in range(6)]).mean(
                0
            )
        rel = (ours - naive).abs().mean() / naive.mean()
        assert rel < 0.1, rel
        quantiles = torch.tensor([0.1, 0.5, 0.9])
        q_ours, q_naive = torch.quantile(ours, quantiles), torch.quantile(naive, quantiles)
        assert ((q_ours - q_naive).abs() / q_naive < 0.15).all(), (q_ours, q_naive)
        # and the sampled outputs really differ across masks (dropout on)
        with torch.no_grad():
            assert float(_var_scores(net.train().sample(obs, 25)).min()) > 0


def test_eval_mode_skips_dropout_exactly_and_train_mode_keeps_it():
    torch.manual_seed(0)
    for net, obs in [
        (mlp(obs_dim=3, out_dim=2, hidden=[8, 8], dropout=0.5), torch.randn(5, 3)),
        (
            cnn(obs_shape=(16, 16, 3), out_dim=2, hidden=[8], dropout=0.5, channels=[4, 4]),
            torch.randint(0, 255, (5, 16, 16, 3), dtype=torch.uint8),
        ),
    ]:
        keys = set(net.state_dict())
        assert not any("_eval_layers" in k for k in keys)  # checkpoints are unchanged
        x = net.preprocess(obs).unsqueeze(0)
        assert torch.equal(net.eval()(obs), net.layers(x))  # the identity dropouts, skipped
        net.train()
        assert not torch.equal(net(obs), net(obs))  # dropout on while training


def test_single_net_eval_fast_path_equals_the_layers_and_follows_every_update():
    """A roll-out's forward (views of the parameters, taken once per switch to eval mode) is the
    layers' output bitwise, and stays so through an optimiser step, a load_state_dict, a move
    and a copy, without a switch of mode in between."""
    import copy

    torch.manual_seed(0)
    net = mlp(obs_dim=3, out_dim=2, hidden=[8, 8], dropout=0.5).eval()
    obs = torch.randn(4, 3)

    def layers():  # the generic path: every eval layer as a module call on (1, B, F)
        x = net.preprocess(obs).unsqueeze(0)
        for layer in net._eval_layers:
            x = layer(x)
        return x

    before = net(obs)
    assert torch.equal(before, layers())
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    net.layers(net.preprocess(obs).unsqueeze(0)).sum().backward()
    opt.step()  # in place, in eval mode: no train() call clears the views
    assert not torch.equal(net(obs), before) and torch.equal(net(obs), layers())
    net.load_state_dict({k: v + 1 for k, v in net.state_dict().items()})
    assert torch.equal(net(obs), layers())
    net.obs_mean.copy_(torch.full((3,), 0.5))  # as a fit sets the normalisation
    assert torch.equal(net(obs), layers())
    net.double()  # new tensors, changed, then new ones again
    with torch.no_grad():
        net.layers[0].weight.add_(1.0)
    net.float()
    assert torch.equal(net(obs), layers())
    twin = copy.deepcopy(net)
    with torch.no_grad():
        twin.layers[0].weight.add_(1.0)
    assert not torch.equal(twin(obs), net(obs))
    assert torch.equal(net(obs), layers())
