# RL Baselines3 Zoo's tuned settings (rl-baselines3-zoo hyperparams/dqn.yml and qrdqn.yml, the versions
# behind its benchmark.md), by algorithm, then Gymnasium id; LunarLander's are for v2. Read by
# analysis/zoo.py (RL_ZOO): each entry is handed to Stable-Baselines3's DQN / sb3-contrib's QR-DQN as it
# stands (n_timesteps is the budget), and every value is part of a peer's cell in the ledger
# (zoo.peer_variant_hash): change one and the ledger's rows of that cell no longer stand for it.
# Numbers are written so that every YAML reader reads them alike: integers without separators, floats
# with a decimal point.
dqn:
  CartPole-v1:
    n_timesteps: 50000
    learning_rate: 2.3e-3
    batch_size: 64
    buffer_size: 100000
    learning_starts: 1000
    gamma: 0.99
    target_update_interval: 10
    train_freq: 256
    gradient_steps: 128
    exploration_fraction: 0.16
    exploration_final_eps: 0.04
    policy_kwargs: {net_arch: [256, 256]}
  Acrobot-v1:
    n_timesteps: 100000
    learning_rate: 6.3e-4
    batch_size: 128
    buffer_size: 50000
    learning_starts: 0
    gamma: 0.99
    target_update_interval: 250
    train_freq: 4
    gradient_steps: -1
    exploration_fraction: 0.12
    exploration_final_eps: 0.1
    policy_kwargs: {net_arch: [256, 256]}
  MountainCar-v0:
    n_timesteps: 120000
    learning_rate: 4.0e-3
    batch_size: 128
    buffer_size: 10000
    learning_starts: 1000
    gamma: 0.98
    target_update_interval: 600
    train_freq: 16
    gradient_steps: 8
    exploration_fraction: 0.2
    exploration_final_eps: 0.07
    policy_kwargs: {net_arch: [256, 256]}
  LunarLander-v3:
    n_timesteps: 100000
    learning_rate: 6.3e-4
    batch_size: 128
    buffer_size: 50000
    learning_starts: 0
    gamma: 0.99
    target_update_interval: 250
    train_freq: 4
    gradient_steps: -1
    exploration_fraction: 0.12
    exploration_final_eps: 0.1
    policy_kwargs: {net_arch: [256, 256]}
qrdqn:
  CartPole-v1:
    n_timesteps: 50000
    learning_rate: 2.3e-3
    batch_size: 64
    buffer_size: 100000
    learning_starts: 1000
    gamma: 0.99
    target_update_interval: 10
    train_freq: 256
    gradient_steps: 128
    exploration_fraction: 0.16
    exploration_final_eps: 0.04
    policy_kwargs: {net_arch: [256, 256], n_quantiles: 10}
  Acrobot-v1:
    n_timesteps: 100000
    learning_rate: 6.3e-4
    batch_size: 128
    buffer_size: 50000
    learning_starts: 0
    gamma: 0.99
    target_update_interval: 250
    train_freq: 4
    gradient_steps: -1
    exploration_fraction: 0.12
    exploration_final_eps: 0.1
    policy_kwargs: {net_arch: [256, 256], n_quantiles: 25}
  MountainCar-v0:
    n_timesteps: 120000
    learning_rate: 4.0e-3
    batch_size: 128
    buffer_size: 10000
    learning_starts: 1000
    gamma: 0.98
    target_update_interval: 600
    train_freq: 16
    gradient_steps: 8
    exploration_fraction: 0.2
    exploration_final_eps: 0.07
    policy_kwargs: {net_arch: [256, 256], n_quantiles: 25}
  LunarLander-v3:
    n_timesteps: 100000
    # a linear lr schedule (sb3's "lin_<initial>"): from 1.5e-3 down to 0
    learning_rate: lin_1.5e-3
    batch_size: 128
    buffer_size: 100000
    learning_starts: 10000
    gamma: 0.995
    target_update_interval: 1
    train_freq: 256
    gradient_steps: -1
    exploration_fraction: 0.24
    exploration_final_eps: 0.18
    policy_kwargs: {net_arch: [256, 256], n_quantiles: 170}
