# ERMTD3 (ermrl.sb3): TD3 with AN2N exploration and ERM replay.
# The ERM paper's unified settings (docs/algorithms.md): 2x256 ReLU networks, Adam 1e-3,
# batch 100, a 1e6 buffer, 1e4 uniform-random warm-up steps, one update per env step, 1e6 steps
# on its four MuJoCo tasks (v5 here, v2 in the paper); `default` serves any other env.
# AN2N is the exploration: no noise_type (the algorithm refuses action noise); its
# evaluation rounds run every 4000 steps over 10 episodes, as in the paper. ERM's
# schedule takes T from the zoo's n_timesteps or -n: it is never typed here.
#   python -m ermrl.sb3.zoo train --algo erm_td3 --env Hopper-v5
default: &paper
  n_timesteps: 1000000
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[256, 256])"
  learning_rate: 0.001
  batch_size: 100
  buffer_size: 1000000
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  eval_every: 4000
  eval_episodes: 10
HalfCheetah-v5: *paper
Hopper-v5: *paper
Walker2d-v5: *paper
Swimmer-v5: *paper
# A quick check on Pendulum-v1: 10,000 steps, 64x64 networks, 1,000 warm-up steps.
Pendulum-v1:
  <<: *paper
  n_timesteps: 10000
  policy_kwargs: "dict(net_arch=[64, 64])"
  learning_starts: 1000
  eval_every: 2000
  eval_episodes: 5
