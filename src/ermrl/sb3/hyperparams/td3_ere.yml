# SB3's own TD3 over ermrl's EREReplayBuffer: the buffer route, open to any stock zoo
# algorithm. The paper's TD3 settings and its N(0, 0.1^2) exploration noise.
# replay_buffer_class is a string, which the zoo evaluates (its enjoy needs a string there).
# total_timesteps='learn' and the LearnSchedule callback: ERE's schedule takes T from the
# zoo's n_timesteps or -n (a number typed here would not follow -n).
#   python -m rl_zoo3.train --algo td3 --env Hopper-v5 \
#       --conf-file "$(python -m ermrl.sb3.zoo hyperparams td3_ere)"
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
  noise_type: normal
  noise_std: 0.1
  replay_buffer_class: "__import__('ermrl.sb3').sb3.EREReplayBuffer"
  replay_buffer_kwargs: "dict(total_timesteps='learn')"
  callback: ermrl.sb3.schedule.LearnSchedule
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
