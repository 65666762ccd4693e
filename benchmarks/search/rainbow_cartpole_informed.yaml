# Informed trials queued into the rainbow_cartpole_solve_cost study before its pieces
# (python benchmarks/search_trials.py ... --enqueue benchmarks/search/rainbow_cartpole_informed.yaml).
# Each is a point of the search space named after where it comes from; the sampler goes on after them.
- why: rainbow_cartpole as it is, only stopped at its first periodic eval of 500 (every 5k env steps)
  params:
    env.num_envs: 1
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[64,64]"
    optimizer.lr: 1.0e-3
    lr_schedule.end_factor: 0.1
    target_update.tau: 0.01
    replay.n_step: 3
    agent.batch_size: 128
    agent.learning_starts: 1000
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: the same, evaluated every 2.5k env steps (an earlier chance to stop before end-of-training variance)
  params:
    env.num_envs: 1
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[64,64]"
    optimizer.lr: 1.0e-3
    lr_schedule.end_factor: 0.1
    target_update.tau: 0.01
    replay.n_step: 3
    agent.batch_size: 128
    agent.learning_starts: 1000
    agent.gamma: 0.99
    eval.every_env_steps: 2500
- why: the cartpole preset's solver (8 envs, 128x128, lr 9.1e-3, tau 0.254 per iteration, batch 32, 250 warm-up) with Rainbow's six ingredients
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 1.0
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 32
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: the same at half its lr and tau, a middle way between the two
  params:
    env.num_envs: 4
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 4.0e-3
    lr_schedule.end_factor: 0.1
    target_update.tau: 0.1
    replay.n_step: 3
    agent.batch_size: 64
    agent.learning_starts: 500
    agent.gamma: 0.99
    eval.every_env_steps: 2500

# Queued before the second piece: piece 1's best (trial 2: the cartpole preset's solver with Rainbow's
# ingredients, 5/6 at 16 core-s per solved seed), one change at a time.
- why: "piece 1's best (trial 2, 5/6) with its lr decaying to 10%: steadier at the end, where its miss fell"
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 0.1
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 32
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: "piece 1's best with two updates per iteration"
  params:
    env.num_envs: 8
    agent.gradient_steps: 2
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 1.0
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 32
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: "piece 1's best with a batch of 64"
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 1.0
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 64
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: "piece 1's best with noisier layers (sigma0 0.05)"
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.05
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 1.0
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 32
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: "piece 1's best with its lr decaying to 10% and a batch of 64"
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 0.1
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 64
    agent.learning_starts: 250
    agent.gamma: 0.99
    eval.every_env_steps: 5000
- why: "piece 1's best with gamma 0.98"
  params:
    env.num_envs: 8
    agent.gradient_steps: 1
    network.sigma0: 0.01
    network.hidden_sizes: "[128,128]"
    optimizer.lr: 9.1e-3
    lr_schedule.end_factor: 1.0
    target_update.tau: 0.254
    replay.n_step: 3
    agent.batch_size: 32
    agent.learning_starts: 250
    agent.gamma: 0.98
    eval.every_env_steps: 5000
