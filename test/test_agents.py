# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""UA2-MDC, TD3 and DDPG behaviour: masks, UCB choice, noise, parameter counts, checkpoints."""

import dataclasses

import numpy as np
from policies import load_agent, make_agent, save_checkpoint, seed_everything, Transition
from policies.buffer import ReplaySamples
from policies.config import UA2MDCConfig
from policies.files.checkpoint import checkpoint_dict, from_bytes, to_bytes
from policies.registry import default_config
import pytest
import torch

LOW, HIGH = [-1.0, -1.0], [1.0, 1.0]


def small_ua2mdc(**overrides):
    settings = {'hidden_sizes': (32, 32), 'num_quantiles': 8, 'batch_size': 16,
                'buffer_size': 1000, 'learning_starts': 16}
    settings.update(overrides)
    return make_agent('ua2mdc', 8, LOW, HIGH, UA2MDCConfig(**settings), seed=0)


def random_batch(k=16, num_masks=5, obs_dim=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    return ReplaySamples(
        obs=torch.randn(k, obs_dim, generator=g), action=torch.rand(k, 2, generator=g) * 2 - 1,
        reward=torch.randn(k, generator=g), next_obs=torch.randn(k, obs_dim, generator=g),
        terminated=torch.zeros(k), mask=torch.ones(k, num_masks))


@pytest.mark.parametrize('algorithm, expected', [
    ('ddpg', 137_475), ('td3', 206_340),
    # noisy actor: 2 x (8*256+256 + 256*256+256 + 256*2+2) = 137,220 (mu and sigma);
    # 5 quantile critics: 5 x ((10*256+256) + (256*256+256) + (256*16+16)) = 363,600
    ('ua2mdc', 137_220 + 363_600),
])
def test_parameter_counts(algorithm, expected):
    assert make_agent(algorithm, 8, LOW, HIGH).parameter_count() == expected


def test_masked_sample_gives_zero_gradient_to_its_critic():
    seed_everything(0)
    agent = small_ua2mdc()
    batch = random_batch()
    mask = torch.ones(16, 5)
    mask[:, 2] = 0.0            # critic 2 sees no sample of this batch
    mask[3, 0] = 0.0            # critic 0 misses sample 3 only
    batch = batch._replace(mask=mask)
    before = [p.detach().clone() for p in agent.critic.parameters()]
    agent.update(batch)
    after = list(agent.critic.parameters())
    for b, a in zip(before, after):
        # critic 2 (index 2 of the ensemble axis) received no gradient, so Adam left it alone
        assert torch.equal(b[2], a.detach()[2])
        assert not torch.equal(b[1], a.detach()[1])

    # critic 0's gradient does not depend on sample 3's target at all
    def critic0_grad(reward3):
        torch.manual_seed(5)
        rewards = batch.reward.clone()
        rewards[3] = reward3
        fresh = small_ua2mdc()
        fresh.critic.load_state_dict(agent.critic.state_dict())
        loss, _ = fresh.critic_loss(batch._replace(reward=rewards))   # eq. (6), the real one
        loss.backward()
        return [p.grad[0].clone() for p in fresh.critic.parameters()]
    g1, g2 = critic0_grad(0.0), critic0_grad(1000.0)
    assert all(torch.allclose(x, y) for x, y in zip(g1, g2))


def test_ucb_picks_argmax_of_hand_built_score():
    agent = small_ua2mdc(num_critics=3, num_quantiles=4)
    candidates = torch.tensor([[0.1, 0.0], [0.2, 0.0], [0.3, 0.0]])
    # per critic k and candidate c, quantiles chosen so CVaR_0.5 = mean of the lowest two
    table = torch.tensor([
        [[0., 0., 9., 9.], [1., 1., 1., 1.], [2., 2., 2., 2.]],
        [[0., 0., 9., 9.], [1., 1., 1., 1.], [-2., -2., 0., 0.]],
        [[0., 0., 9., 9.], [1., 1., 1., 1.], [3., 3., 3., 3.]],
    ])  # (M=3, C=3, N=4)

    class FixedCritic(torch.nn.Module):
        def forward(self, obs, action):
            return table
    agent.critic = FixedCritic()
    obs = torch.zeros(1, 8)
    # CVaR per critic: c0 -> 0,0,0 ; c1 -> 1,1,1 ; c2 -> 2,-2,3
    for lam in (0.0, 1.0, -1.0):
        _, mean, std, score = agent.score_candidates(obs, candidates, 0.5, lam)
        cvar = np.array([[0, 1, 2], [0, 1, -2], [0, 1, 3]], dtype=float)
        expected = cvar.mean(0) + lam * cvar.std(0)
        assert np.allclose(score.numpy(), expected)
        assert int(torch.argmax(score)) == int(np.argmax(expected))
    # lambda 1 favours the disputed candidate 2; lambda 0 and -1 the safe candidate 1
    assert int(torch.argmax(agent.score_candidates(obs, candidates, 0.5, 1.0)[3])) == 2
    assert int(torch.argmax(agent.score_candidates(obs, candidates, 0.5, 0.0)[3])) == 1


def test_candidates_differ_under_noise_and_mean_action_is_deterministic():
    seed_everything(0)
    agent = small_ua2mdc()
    obs = torch.randn(1, 8)
    candidates = agent.actor.candidates(obs, 5)[:, 0]
    assert candidates.shape == (5, 2)
    assert torch.unique(candidates, dim=0).shape[0] == 5
    m1, m2 = agent.actor.mean_action(obs), agent.actor.mean_action(obs)
    assert torch.equal(m1, m2)


def test_act_returns_action_in_bounds_and_finite_diagnostics():
    agent = make_agent('ua2mdc', 3, [-2.0, 0.0], [2.0, 10.0],
                       UA2MDCConfig(hidden_sizes=(16,), num_quantiles=4, buffer_size=10))
    for explore in (True, False):
        action, diag = agent.act(np.zeros(3), explore=explore)
        assert action.shape == (2,)
        assert -2.0 <= action[0] <= 2.0 and 0.0 <= action[1] <= 10.0
        assert all(np.isfinite(v) for v in diag)
    with pytest.raises(ValueError):
        agent.act(np.zeros(4))
    with pytest.raises(ValueError):
        agent.act(np.array([0.0, np.nan, 0.0]))


def test_truncation_bootstraps_and_termination_does_not():
    """
    A truncated transition (a time limit) keeps the bootstrap term gamma Q'(s', mu'(s')).

    A terminated one's target is the reward alone. Both built through store() and sample().
    """
    seed_everything(0)
    agent = make_agent('td3', 8, LOW, HIGH, default_config(
        'td3', hidden_sizes=(16,), batch_size=1, buffer_size=1, learning_starts=1,
        target_policy_noise=0.0, target_noise_clip=0.0))
    rng = np.random.default_rng(0)
    obs, next_obs = rng.normal(size=(2, 8)).astype(np.float32)
    agent.store(Transition(obs, [0.5, -0.5], 1.5, next_obs, terminated=False, truncated=True))
    truncated = agent.buffer.sample(1)
    assert truncated.terminated.tolist() == [0.0]
    # a one-slot memory: this transition replaces the truncated one
    agent.store(Transition(obs, [0.5, -0.5], 1.5, next_obs, terminated=True, truncated=False))
    terminated = agent.buffer.sample(1)
    assert terminated.terminated.tolist() == [1.0]
    with torch.no_grad():
        s, a, s2 = (torch.from_numpy(x).view(1, -1) for x in
                    (obs, np.array([0.5, -0.5], np.float32), next_obs))
        q = agent.critic(s, a)[:, 0, 0]                                    # (2 critics,)
        next_q = agent.critic_target(s2, agent.actor_target(s2))[:, 0, 0].min()
        for batch, target in ((truncated, 1.5 + 0.99 * next_q), (terminated, 1.5)):
            loss, _ = agent.critic_loss(batch)
            assert next_q.abs() > 0
            assert float(loss) == pytest.approx(float(((q - target) ** 2).sum()), rel=1e-5)


def test_store_rejects_bad_transitions_and_keeps_buffer():
    agent = small_ua2mdc()
    good = Transition(np.zeros(8), np.zeros(2), 0.0, np.zeros(8), False, True)
    agent.store(good)
    for bad in (good._replace(obs=np.zeros(7)), good._replace(reward=float('nan')),
                good._replace(action=np.array([0.0, np.inf]))):
        with pytest.raises(ValueError):
            agent.store(bad)
    assert len(agent.buffer) == 1
    assert agent.buffer.truncated[0] and agent.buffer.terminated[0] == 0.0


def test_bootstrap_mask_proportion():
    agent = small_ua2mdc(mask_probability=0.75, buffer_size=5000)
    t = Transition(np.zeros(8), np.zeros(2), 0.0, np.zeros(8), False, False)
    for _ in range(4000):
        agent.store(t)
    fraction = agent.buffer.mask[:4000].mean()
    # 20,000 Bernoulli(0.75) bits: std of the mean is 0.003
    assert abs(fraction - 0.75) < 0.015


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3', 'ddpg'])
def test_checkpoint_round_trip(tmp_path, algorithm):
    seed_everything(0)
    config = default_config(algorithm, hidden_sizes=(16, 16), buffer_size=10)
    agent = make_agent(algorithm, 8, LOW, HIGH, config)
    path = tmp_path / 'agent.pt'
    save_checkpoint(path, agent, {'seed': 0})
    loaded = load_agent(path)
    assert loaded.algorithm == algorithm and loaded.config == agent.config
    for name, net in agent.networks().items():
        for (k, a), (_, b) in zip(net.state_dict().items(),
                                  loaded.networks()[name].state_dict().items()):
            assert torch.equal(a, b), (name, k)
    obs = torch.randn(4, 8)
    assert torch.equal(agent.actor.mean_action(obs), loaded.actor.mean_action(obs))
    assert not list(tmp_path.glob('.*tmp'))  # no temporary file left behind


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3'])
def test_a_policy_checkpoint_holds_half_and_its_targets_start_as_copies(tmp_path, algorithm):
    """POLICY_NETWORKS only: half the bytes; loaded, each target equals its trained network."""
    from policies.files.checkpoint import POLICY_NETWORKS
    seed_everything(0)
    config = default_config(algorithm, hidden_sizes=(32, 32), buffer_size=200, batch_size=8,
                            learning_starts=8)
    agent = make_agent(algorithm, 8, LOW, HIGH, config)
    rng = np.random.default_rng(0)
    for _ in range(40):   # trained a little: its targets now lag its networks
        agent.store(Transition(rng.normal(size=8), rng.uniform(-1, 1, 2), 1.0,
                               rng.normal(size=8), False, False))
        agent.train_step()
    assert not torch.equal(agent.critic.layers[0].weight, agent.critic_target.layers[0].weight)
    full, policy = tmp_path / 'full.pt', tmp_path / 'policy.pt'
    save_checkpoint(full, agent)
    save_checkpoint(policy, agent, networks=POLICY_NETWORKS)
    assert policy.stat().st_size < 0.55 * full.stat().st_size
    loaded = load_agent(policy)
    for name in POLICY_NETWORKS:
        online, target = loaded.networks()[name], loaded.networks()[f'{name}_target']
        for (key, a), b, c in zip(agent.networks()[name].state_dict().items(),
                                  online.state_dict().values(), target.state_dict().values()):
            assert torch.equal(a, b) and torch.equal(a, c), (name, key)


def test_corrupt_or_mismatched_weights_are_rejected_and_change_nothing():
    agent = small_ua2mdc()
    before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    data = to_bytes(checkpoint_dict(agent))
    with pytest.raises(ValueError):
        from_bytes(data[: len(data) // 2])
    bad = checkpoint_dict(small_ua2mdc(hidden_sizes=(32, 16)))
    with pytest.raises(ValueError):
        agent.load_state_dict(bad['weights'])
    weights = {net: {k: v.clone() for k, v in sd.items()}
               for net, sd in checkpoint_dict(agent)['weights'].items()}
    weights['critic']['layers.0.weight'][0, 0, 0] = float('nan')
    with pytest.raises(ValueError):
        agent.load_state_dict(weights)
    for k, v in agent.actor.state_dict().items():
        assert torch.equal(v, before[k])
    assert torch.isfinite(agent.critic.layers[0].weight).all()


@pytest.mark.parametrize('algorithm', ['ua2mdc', 'td3'])
def test_an_update_with_non_finite_loss_is_skipped_and_counted(algorithm):
    agent = make_agent(algorithm, 4, [-1.0], [1.0], default_config(
        algorithm, hidden_sizes=(8,), buffer_size=10, batch_size=4, learning_starts=1,
        **({'num_quantiles': 4} if algorithm == 'ua2mdc' else {'policy_delay': 1})))
    before = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    actor_before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    poisoned = ReplaySamples(obs=torch.zeros(4, 4), action=torch.zeros(4, 1),
                             reward=torch.tensor([0.0, float('nan'), 0.0, 0.0]),
                             next_obs=torch.zeros(4, 4), terminated=torch.zeros(4),
                             mask=torch.ones(4, agent.num_masks or 1))
    metrics = agent.update(poisoned)
    assert metrics['updates/skipped'] >= 1 and agent.skipped_updates >= 1
    for key, value in agent.critic.state_dict().items():
        assert torch.equal(value, before[key]), key          # nothing written into weights
    assert all(torch.isfinite(v).all() for v in agent.actor.state_dict().values())
    assert set(actor_before) == set(agent.actor.state_dict())
    for state in agent.critic_optimizer.state.values():
        assert all(torch.isfinite(t).all() for t in state.values() if torch.is_tensor(t))


def test_the_registry_is_the_one_list_of_algorithms():
    from policies.files.checkpoint import agent_from_checkpoint, checkpoint_dict
    from policies.registry import algorithm_names, algorithm_spec
    assert algorithm_names() == ('ua2mdc', 'td3', 'ddpg')
    for name in algorithm_names():
        spec = algorithm_spec(name)
        agent = make_agent(name, 8, LOW, HIGH, spec.default_config(hidden_sizes=(8,)))
        assert agent.algorithm == name and isinstance(agent.config, spec.config_class)
        # a checkpoint names its algorithm, and the registry builds it back
        assert agent_from_checkpoint(checkpoint_dict(agent)).algorithm == name
    assert make_agent('ddpg', 8, LOW, HIGH).config.num_critics == 1
    with pytest.raises(ValueError, match='choose one of ua2mdc, td3, ddpg'):
        algorithm_spec('sac')
    with pytest.raises(ValueError, match='a ua2mdc agent needs a UA2MDCConfig, got a TD3Config'):
        make_agent('ua2mdc', 8, LOW, HIGH, algorithm_spec('td3').default_config())
    # the base agent stores no masks unless told: TD3 / DDPG carry none, UA2-MDC one per critic
    assert make_agent('td3', 8, LOW, HIGH).buffer.mask.shape[1] == 0
    assert make_agent('ua2mdc', 8, LOW, HIGH).buffer.mask.shape[1] == 5


def test_a_compact_buffer_state_stores_each_observation_once_and_expands_exactly():
    import numpy as np
    from policies.buffer import compact_state, expand_state, ReplayBuffer
    buffer = ReplayBuffer(6, 2, 1, 1, 1.0, np.random.default_rng(0))
    # two episodes: steps 0-2 end in a crash, 3-4 are cut off; -0.0 must come back as -0.0
    episodes = [[[0.0, 1.0], [0.5, -0.0], [1.0, 2.0], [9.0, 9.0]],
                [[3.0, 3.0], [4.0, 4.0], [5.0, 5.0]]]
    for trajectory, end in zip(episodes, ('terminated', 'truncated')):
        for i in range(len(trajectory) - 1):
            last = i == len(trajectory) - 2
            buffer.add(trajectory[i], [0.1], 1.0, trajectory[i + 1],
                       last and end == 'terminated', last and end == 'truncated')
    state = buffer.state_dict()
    compact = compact_state(state)
    assert 'next_obs' not in compact
    assert compact['next_obs_rows'].tolist() == [2, 4]   # each episode's last step
    again = expand_state(compact)
    assert again.keys() == state.keys()
    assert again['next_obs'].view(torch.int32).equal(state['next_obs'].view(torch.int32))
    assert str(again['next_obs'][0, 1].item()) == '-0.0'
    # +0.0 after an obs of -0.0 equals it as a number but not bit for bit: that row is kept
    state['next_obs'][0, 1] = 0.0
    compact = compact_state(state)
    assert compact['next_obs_rows'].tolist() == [0, 2, 4]
    assert str(expand_state(compact)['next_obs'][0, 1].item()) == '0.0'


def test_both_backends_resolve_decision_settings_alike_and_refuse_the_same_mistakes():
    """One resolver: the configuration's defaults, the lambda in force, the same checks."""
    from policies.decisions import resolve_decision
    config = UA2MDCConfig(cvar_alpha=0.3, ucb_lambda=1.5, deploy_lambda=-0.5, num_candidates=7)
    as_dict = dataclasses.asdict(config)   # what an ONNX model's metadata holds
    for explore, lam in ((True, 1.5), (False, -0.5)):
        assert resolve_decision(config, explore) == resolve_decision(as_dict, explore) == \
            (0.3, lam, 7)
    assert resolve_decision(config, False, alpha=0.1, ucb_lambda=2.0, num_candidates=1) == \
        (0.1, 2.0, 1)
    for bad in ({'alpha': 0.0}, {'alpha': 1.5}, {'num_candidates': 0},
                {'ucb_lambda': float('inf')}):
        for source in (config, as_dict):
            with pytest.raises(ValueError):
                resolve_decision(source, True, **bad)
