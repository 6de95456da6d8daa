"""ERMTD3 (TD3 + AN2N + ERM) through Stable-Baselines3's API, on Pendulum-v1 (docs/sb3.md)."""

from stable_baselines3.common.evaluation import evaluate_policy

from ermrl.sb3 import ERMTD3

model = ERMTD3("MlpPolicy", "Pendulum-v1", learning_starts=1000, learning_rate=1e-3, seed=0,
               policy_kwargs=dict(net_arch=[64, 64]), eval_every=2000, eval_episodes=5)
model.learn(10_000)
buffer = model.replay_buffer
print(f"key transitions {len(buffer.replay.key)}, non-key {len(buffer.replay.non)}, "
      f"dilemma states {len(model.explorer.memory)}")
mean, std = evaluate_policy(model, model.get_env(), n_eval_episodes=10)
print(f"mean return {mean:.1f} +/- {std:.1f}")
