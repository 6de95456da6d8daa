"""Spec 11, items 11-14: exact math of the learners, against hand-computed values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from ermrl.algos import ALGOS, ddpg, sac, td3
from ermrl.algos.common import LearnerSettings, soft_update, td_target
from ermrl.algos.networks import Actor, Critic, GaussianActor, squashed_log_prob
from ermrl.core.config import RunConfig
from ermrl.core.types import Batch

OBS, ACT, B = 3, 2, 16
CFG = LearnerSettings.of(RunConfig(hidden_sizes=(32, 32)))


def batch(seed=0, terminated=None):
    rng = np.random.default_rng(seed)
    term = rng.random(B) < 0.3 if terminated is None else terminated
    return Batch(rng.standard_normal((B, OBS)).astype(np.float32),
                 rng.uniform(-1, 1, (B, ACT)).astype(np.float32),
                 rng.standard_normal(B).astype(np.float32),
                 rng.standard_normal((B, OBS)).astype(np.float32), term.astype(np.float32))


def leaves_equal(a, b):
    return all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_soft_update_elementwise():
    rng = np.random.default_rng(0)
    target = {"w": rng.standard_normal((4, 5)), "b": rng.standard_normal(5)}
    online = {"w": rng.standard_normal((4, 5)), "b": rng.standard_normal(5)}
    out = soft_update(target, online, 0.005)
    for k in target:
        np.testing.assert_allclose(out[k], 0.005 * online[k] + 0.995 * target[k], atol=1e-7)


def test_td_target_bootstraps_only_without_termination():
    y = td_target(jnp.array([1.0, 1.0]), jnp.array([0.0, 1.0]), jnp.array([10.0, 10.0]), 0.99)
    np.testing.assert_allclose(y, [1.0 + 0.99 * 10.0, 1.0], rtol=1e-6)


def test_td3_target_noise_and_action_bounds():
    mu = jnp.array(np.random.default_rng(1).uniform(-1, 1, (20_000, ACT)), jnp.float32)
    a = td3.smoothed_target_action(mu, jax.random.PRNGKey(0), noise=5.0, clip=0.5)
    eps = np.asarray(a - mu)
    inside = np.abs(np.asarray(mu + eps)) < 1.0 - 1e-6
    assert np.all(np.abs(eps) <= 0.5 + 1e-6)  # clipped noise
    assert np.abs(eps[inside]).max() > 0.49  # the clip is reached with noise 5
    assert np.all(np.abs(np.asarray(a)) <= 1.0)


def test_td3_critic_target_is_min_of_twin_target_critics():
    agent = td3.make(CFG, OBS, ACT)
    s = agent.init(jax.random.PRNGKey(0))
    b = batch()
    _, metrics, _ = agent.update(s, b)
    actor, critic = Actor(CFG.hidden_sizes, ACT), Critic(CFG.hidden_sizes, n=2)
    _, k_noise = jax.random.split(s.key)
    a_next = td3.smoothed_target_action(actor.apply(s.actor_target, b.next_obs), k_noise, 0.2, 0.5)
    q_next = critic.apply(s.critic_target, b.next_obs, a_next)
    q = critic.apply(s.critic, b.obs, b.action)

    def loss(v):
        y = b.reward + 0.99 * (1 - b.terminated) * v
        return float(jnp.sum(jnp.mean((q - y) ** 2, axis=-1)))

    assert float(metrics["critic_loss"]) == pytest.approx(loss(q_next.min(0)), rel=1e-5)
    assert float(metrics["critic_loss"]) != pytest.approx(loss(q_next.max(0)), rel=1e-5)


def test_td3_policy_delay():
    agent = td3.make(CFG, OBS, ACT)
    s0 = agent.init(jax.random.PRNGKey(0))
    s1, m1, _ = agent.update(s0, batch(1))
    assert leaves_equal(s1.actor, s0.actor) and leaves_equal(s1.actor_target, s0.actor_target)
    assert leaves_equal(s1.critic_target, s0.critic_target)
    assert not leaves_equal(s1.critic, s0.critic) and np.isnan(m1["actor_loss"])
    s2, m2, _ = agent.update(s1, batch(2))
    assert not leaves_equal(s2.actor, s1.actor) and np.isfinite(m2["actor_loss"])
    assert not leaves_equal(s2.actor_target, s1.actor_target)
    np.testing.assert_allclose(
        jax.tree.leaves(s2.critic_target)[0],
        0.005 * jax.tree.leaves(s2.critic)[0] + 0.995 * jax.tree.leaves(s1.critic_target)[0],
        atol=1e-6)
    s3, _, _ = agent.update(s2, batch(3))
    assert leaves_equal(s3.actor, s2.actor)


def test_ddpg_target_on_a_hand_built_batch():
    agent = ddpg.make(CFG, OBS, ACT)
    s = agent.init(jax.random.PRNGKey(3))
    b = batch(4, terminated=np.arange(B) % 2 == 0)
    _, metrics, _ = agent.update(s, b)
    actor, critic = Actor(CFG.hidden_sizes, ACT), Critic(CFG.hidden_sizes, n=1)
    q_next = critic.apply(s.critic_target, b.next_obs, actor.apply(s.actor_target, b.next_obs))[0]
    y = b.reward + 0.99 * (1 - b.terminated) * q_next
    q = critic.apply(s.critic, b.obs, b.action)[0]
    assert float(metrics["critic_loss"]) == pytest.approx(float(jnp.mean((q - y) ** 2)), rel=1e-5)


@pytest.mark.parametrize("n", [1, 2])
def test_critic_values_are_the_vmapped_critics_and_their_gradients(n):
    """`values` runs a lone critic as a plain MLP on its parameters' slice (for speed): the same
    Q and, to float32 rounding, the same gradients as the vmapped ensemble, in its shapes."""
    rng = np.random.default_rng(n)
    obs, act = (rng.standard_normal((100, k)).astype(np.float32) for k in (17, 6))
    critic = Critic((256, 256), n=n)
    p = critic.init(jax.random.PRNGKey(n), obs[:1], act[:1])
    np.testing.assert_allclose(critic.values(p, obs, act), critic.apply(p, obs, act),
                               rtol=1e-6, atol=1e-6)

    def loss(f):
        return lambda p, a: jnp.mean((f(p, obs, a) - 1.0) ** 2)

    g_values = jax.jit(jax.grad(loss(critic.values), argnums=(0, 1)))(p, act)
    g_apply = jax.jit(jax.grad(loss(critic.apply), argnums=(0, 1)))(p, act)
    assert jax.tree.structure(g_values) == jax.tree.structure(g_apply)
    for x, y in zip(jax.tree.leaves(g_values), jax.tree.leaves(g_apply)):
        assert x.shape == y.shape
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-6)


def test_tanh_log_prob_matches_finite_difference_of_the_cdf():
    rng = np.random.default_rng(0)
    mean, log_std = rng.normal(size=200), rng.uniform(-2, 1, 200)
    u = mean + np.exp(log_std) * rng.normal(size=200)
    u = np.clip(u, -3, 3)
    a, h = np.tanh(u), 1e-6
    cdf = lambda x: stats.norm.cdf((np.arctanh(x) - mean) / np.exp(log_std))
    ref = np.log((cdf(np.minimum(a + h, 1 - 1e-15)) - cdf(a - h)) / (2 * h))
    got = squashed_log_prob(jnp.array(u[:, None]), jnp.array(mean[:, None]),
                            jnp.array(log_std[:, None]))
    np.testing.assert_allclose(np.asarray(got), ref, rtol=2e-3, atol=2e-3)


def test_sac_soft_target_uses_min_minus_alpha_logp():
    y = sac.soft_target(jnp.array([1.0, 2.0]), jnp.array([0.0, 1.0]),
                        jnp.array([[3.0, 5.0], [4.0, 1.0]]), jnp.array([-0.5, 0.7]),
                        jnp.float32(0.2), 0.9)
    np.testing.assert_allclose(y, [1.0 + 0.9 * (3.0 + 0.2 * 0.5), 2.0], rtol=1e-6)


def test_sac_critic_loss_and_gaussian_head():
    agent = sac.make(CFG, OBS, ACT)
    s = agent.init(jax.random.PRNGKey(5))
    b = batch(6)
    _, metrics, _ = agent.update(s, b)
    actor, critic = GaussianActor(CFG.hidden_sizes, ACT), Critic(CFG.hidden_sizes, n=2)
    _, k_next, _ = jax.random.split(s.key, 3)
    a_next, logp = sac.sample_action(*actor.apply(s.actor, b.next_obs), k_next)
    y = sac.soft_target(b.reward, b.terminated, critic.apply(s.critic_target, b.next_obs, a_next),
                        logp, jnp.float32(1.0), 0.99)
    q = critic.apply(s.critic, b.obs, b.action)
    want = float(jnp.sum(jnp.mean((q - y) ** 2, -1)))
    assert float(metrics["critic_loss"]) == pytest.approx(want, rel=1e-5)


def test_sac_temperature_drives_entropy_to_target():
    """Toy bandit: r = -4 (a - 0.3)^2, terminal. The auto-tuned alpha must settle the policy's
    entropy near the target -dim(A) = -1."""
    agent = sac.make(LearnerSettings.of(RunConfig(algo="sac", hidden_sizes=(32, 32), lr=3e-3)), 1, 1)
    s = agent.init(jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (256, 1)).astype(np.float32)
    b = Batch(np.zeros((256, 1), np.float32), a, (-4 * (a[:, 0] - 0.3) ** 2).astype(np.float32),
              np.zeros((256, 1), np.float32), np.ones(256, np.float32))
    entropies = []
    for i in range(4000):
        s, m, _ = agent.update(s, b)
        if i >= 3000:
            entropies.append(float(m["entropy"]))
    assert np.mean(entropies) == pytest.approx(-1.0, abs=0.25)


@pytest.mark.parametrize("make", [s.make for s in ALGOS.values()], ids=list(ALGOS))
def test_train_step_is_update_then_behaviour_and_consumes_its_state(make):
    """The loop's fused call gives, bit for bit, the state and metrics of `update` and the
    behaviour that a separate call on the new state would, over several steps (TD3's delay
    included); the state it was given is donated (its buffers deleted), the pure `update`'s
    is not."""
    agent = make(CFG, OBS, ACT)
    pure = agent.init(jax.random.PRNGKey(5))
    fused = jax.tree.map(jnp.copy, pure)
    obs = np.random.default_rng(6).standard_normal(OBS).astype(np.float32)
    for i in range(4):
        before = fused
        pure, m_pure, td_pure = agent.update(pure, batch(10 + i))
        fused, m_fused, td_fused, (loc, scale) = agent.train_step(fused, batch(10 + i), obs)
        assert leaves_equal(pure, fused)
        assert all(np.array_equal(m_pure[k], m_fused[k], equal_nan=True) for k in m_pure)
        assert np.array_equal(td_pure, td_fused)
        want_loc, want_scale = agent.behaviour(fused, obs)
        assert np.array_equal(loc, want_loc) and np.array_equal(scale, want_scale)
        assert all(x.is_deleted() for x in jax.tree.leaves(before))
        assert not any(x.is_deleted() for x in jax.tree.leaves(pure))


@pytest.mark.parametrize("make", [s.make for s in ALGOS.values()], ids=list(ALGOS))
def test_init_holds_no_buffer_twice_and_compiles_to_the_same_bits(make):
    """Targets start equal to their networks but as copies: donating a state that held one
    buffer twice would fail. The engine compiles init (flax's eager init costs ~2 s a run): the
    same bits as eager, so a run's networks do not depend on it."""
    agent = make(CFG, OBS, ACT)
    eager, compiled = agent.init(jax.random.PRNGKey(5)), jax.jit(agent.init)(jax.random.PRNGKey(5))
    assert jax.tree.structure(eager) == jax.tree.structure(compiled)
    for x, y in zip(jax.tree.leaves(eager), jax.tree.leaves(compiled)):
        assert x.dtype == y.dtype and np.asarray(x).tobytes() == np.asarray(y).tobytes()
    for state in (eager, compiled):
        pointers = [x.unsafe_buffer_pointer() for x in jax.tree.leaves(state) if x.size > 1]
        assert len(set(pointers)) == len(pointers)
