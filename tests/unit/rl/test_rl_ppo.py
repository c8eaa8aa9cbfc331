"""PPO: GAE on hand-computed chains, a real learning check, checkpoint + resume after a kill."""

from __future__ import annotations

import csv
from functools import partial

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ecorust.exceptions import ConfigError  # noqa: E402
from ecorust.rl.ppo import PPOConfig, compute_gae, train  # noqa: E402
from ecorust.rl.toy import RedLightEnv, human_action  # noqa: E402
from ecorust.rl.vector import AgentVectorEnv  # noqa: E402


def _step(keys, reward, value, next_value, done):
    return {
        "keys": np.asarray(keys, dtype=np.int64),
        "reward": np.asarray(reward, dtype=np.float64),
        "value": np.asarray(value, dtype=np.float64),
        "next_value": np.asarray(next_value, dtype=np.float64),
        "done": np.asarray(done, dtype=bool),
    }


def test_rl_gae_chains_agents_by_key_across_reordering_and_departures():
    gamma, lam = 0.9, 0.8
    # Agent 1 lives 3 steps then terminates; agent 2 appears at step 1 and is cut by the rollout end;
    # the order of agents changes between steps.
    steps = [
        _step([1], [1.0], [0.5], [0.4], [False]),
        _step([2, 1], [2.0, 1.0], [0.3, 0.4], [0.2, 0.6], [False, False]),
        _step([1, 2], [1.0, 0.5], [0.6, 0.2], [0.0, 0.1], [True, False]),
    ]
    adv, ret = compute_gae(steps, gamma, lam)
    d = {}
    for t, s in enumerate(steps):
        for i, k in enumerate(s["keys"]):
            d[(t, int(k))] = s["reward"][i] + gamma * s["next_value"][i] - s["value"][i]
    a1_2 = d[(2, 1)]
    a1_1 = d[(1, 1)] + gamma * lam * a1_2
    a1_0 = d[(0, 1)] + gamma * lam * a1_1
    a2_2 = d[(2, 2)]
    a2_1 = d[(1, 2)] + gamma * lam * a2_2
    expected = np.array([a1_0, a2_1, a1_1, a1_2, a2_2])
    np.testing.assert_allclose(adv, expected, rtol=1e-12)
    np.testing.assert_allclose(ret, expected + np.array([0.5, 0.3, 0.4, 0.6, 0.2]), rtol=1e-12)


@pytest.mark.parametrize(
    ("field", "value"),
    [("updates", 0), ("gamma", 1.5), ("clip_coef", 0.0), ("hidden_size", 0), ("learning_rate", -1.0)],
)
def test_rl_ppo_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=field):
        PPOConfig(**{field: value}).validate()


def test_rl_ppo_config_round_trips_through_dict():
    config = PPOConfig(updates=7, adam_betas=(0.8, 0.9))
    assert PPOConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match="unknown"):
        PPOConfig.from_dict({"nope": 1})


def _make_toy(seed: int, horizon: int = 160, envs: int = 8) -> AgentVectorEnv:
    return AgentVectorEnv([partial(RedLightEnv, horizon=horizon)] * envs, seed=seed)


def _evaluate(policy, seeds=range(100, 108)) -> float:
    """Mean undiscounted return per vehicle on held-out toy episodes."""
    env = RedLightEnv(horizon=160)
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        totals: dict[str, float] = {}
        while env.agents:
            agents = list(env.agents)
            action = policy(np.stack([obs[a] for a in agents]))
            obs, rewards, _, _, _ = env.step({a: action[i : i + 1] for i, a in enumerate(agents)})
            for agent, reward in rewards.items():
                totals[agent] = totals.get(agent, 0.0) + reward
        returns.extend(totals.values())
    return float(np.mean(returns))


def _greedy(model):
    def act(obs):
        with torch.no_grad():
            return np.clip(model.actor(torch.from_numpy(obs)).numpy()[:, 0], -1.0, 1.0)

    return act


def test_rl_ppo_learns_to_approach_a_red_light_without_stopping(tmp_path):
    """A real learning check: the trained policy beats its own start and a greedy human driver."""
    config = PPOConfig(updates=30, rollout_steps=64, hidden_layers=2, hidden_size=64, minibatches=4, seed=3)
    initial = None

    def remember_start(update, total, row):
        nonlocal initial
        if initial is None:
            initial = row

    result = train(_make_toy, config, tmp_path / "run", progress=remember_start)
    torch.manual_seed(3)
    from ecorust.rl.ppo import ActorCritic

    untrained = ActorCritic(5, 5, config)
    before = _evaluate(_greedy(untrained))
    after = _evaluate(_greedy(result.model))
    human = _evaluate(human_action)
    # Stopping costs alpha = 35 per 0.5 s step: the untrained policy (coasting) stops at most lights.
    assert after > before + 300.0, (before, after)
    assert after > human + 50.0, (human, after)
    assert result.updates_done == 30
    assert result.agent_steps == result.history[-1]["agent_steps"]


def test_rl_ppo_resume_after_kill_continues_the_same_run(tmp_path):
    config = PPOConfig(updates=5, rollout_steps=16, hidden_layers=1, hidden_size=16, checkpoint_every=2, seed=1)
    make = partial(_make_toy, horizon=40, envs=2)

    def kill_at_three(update, total, row):
        if update == 3:
            raise KeyboardInterrupt  # stands for a kill: the checkpoint of update 2 survives

    with pytest.raises(KeyboardInterrupt):
        train(make, config, tmp_path, progress=kill_at_three)
    checkpoint = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert checkpoint["update"] == 2
    seen = []
    result = train(make, config, tmp_path, resume=True, progress=lambda u, t, r: seen.append(u))
    assert seen == [3, 4, 5]
    with (tmp_path / "log.csv").open() as handle:
        updates = [int(float(row["update"])) for row in csv.DictReader(handle)]
    assert updates == [1, 2, 3, 4, 5]
    assert result.agent_steps > checkpoint["agent_steps"]
    final = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert final["update"] == 5
    # The resumed run started from the checkpoint's weights, not a fresh initialisation.
    fresh = train(make, PPOConfig(**{**config.to_dict(), "updates": 3, "adam_betas": (0.9, 0.999)}), tmp_path / "fresh")
    assert not torch.equal(fresh.model.actor[0].weight, result.model.actor[0].weight)


def test_rl_ppo_resume_without_checkpoint_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="resume"):
        train(partial(_make_toy, envs=1), PPOConfig(updates=1), tmp_path, resume=True)


def test_rl_ppo_critic_warmup_keeps_the_actor_and_fits_the_critic(tmp_path):
    """During the warm-up updates only the critic moves; afterwards the actor trains as usual."""
    from ecorust.rl.ppo import ActorCritic

    config = PPOConfig(updates=3, rollout_steps=16, hidden_layers=1, hidden_size=16, critic_warmup_updates=3, seed=2)
    make = partial(_make_toy, horizon=40, envs=2)
    result = train(make, config, tmp_path / "warm")
    torch.manual_seed(2)
    start = ActorCritic(5, 5, config)
    for name, value in start.state_dict().items():
        moved = not torch.equal(value, result.model.state_dict()[name])
        assert moved == name.startswith("critic."), name
    assert all(row["kl_coef"] == config.kl_coef for row in result.history)
    later = train(make, PPOConfig(**{**config.to_dict(), "updates": 4, "adam_betas": config.adam_betas}), tmp_path / "after")
    assert not torch.equal(later.model.state_dict()["actor.0.weight"], start.state_dict()["actor.0.weight"])
    with pytest.raises(ConfigError, match="critic_warmup_updates"):
        PPOConfig(critic_warmup_updates=-1).validate()


def test_rl_ppo_warm_start_from_an_exported_policy_loads_its_actor_and_keeps_a_fresh_critic(tmp_path):
    """A shipped policy (actor only) starts a fine-tune: actor and log-std exactly as exported, critic fresh;
    a policy of another width, or a path holding nothing, is a ConfigError naming it."""
    from ecorust.rl.policy import export_policy
    from ecorust.rl.ppo import ActorCritic, warm_start

    config = PPOConfig(updates=2, rollout_steps=16, hidden_layers=1, hidden_size=16, seed=4)
    make = partial(_make_toy, horizon=40, envs=2)
    trained = train(make, config, tmp_path / "base").model
    export_policy(trained, tmp_path / "policy", {"observation": {}, "action": {}})
    torch.manual_seed(9)
    fresh = ActorCritic(5, 5, config)
    critic_before = {k: v.clone() for k, v in fresh.state_dict().items() if k.startswith("critic.")}
    assert warm_start(fresh, tmp_path / "policy") == "policy"
    for name, value in fresh.state_dict().items():
        expected = critic_before[name] if name.startswith("critic.") else trained.state_dict()[name]
        assert torch.equal(value, expected), name
    # Through train(): with every update a critic warm-up update, the actor stays the exported one.
    tuned = train(make, PPOConfig(**{**config.to_dict(), "updates": 1, "critic_warmup_updates": 1,
                                     "adam_betas": config.adam_betas}),
                  tmp_path / "tune", init_from=tmp_path / "policy" / "policy.json").model
    assert torch.equal(tuned.actor[0].weight, trained.actor[0].weight)
    assert torch.equal(tuned.log_std, trained.log_std)
    wide = ActorCritic(5, 5, PPOConfig(hidden_layers=1, hidden_size=32))
    with pytest.raises(ConfigError, match="differs"):
        warm_start(wide, tmp_path / "policy")
    with pytest.raises(ConfigError, match="neither a checkpoint"):
        warm_start(fresh, tmp_path / "nothing")
