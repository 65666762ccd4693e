# Informed trials queued into the lunarlander_solve_cost study before its second piece
# (python benchmarks/search_trials.py ... --enqueue benchmarks/search/lunarlander_informed.yaml).
# Each is a point of the search space named after where it comes from; the sampler goes on after them.
- why: RL Zoo's DQN row at half its update rate (E=4, 2 updates per iteration), a 200k decay, stop at 250
  params:
    env.num_envs: 4
    agent.gradient_steps: 2
    agent.batch_size: 128
    network.hidden_sizes: "[256,256]"
    network.dueling: false
    replay.n_step: 1
    replay.capacity: 50000
    optimizer.lr: 6.3e-4
    target_update.period: 250
    exploration.decay_steps: 25000
    exploration.end: 0.1
    agent.gamma: 0.99
    budget.stop_score: 250
- why: Rainbow's replay-free ingredients on DQN (dueling, 3-step) at half an update per env step
  params:
    env.num_envs: 4
    agent.gradient_steps: 2
    agent.batch_size: 128
    network.hidden_sizes: "[256,256]"
    network.dueling: true
    replay.n_step: 3
    replay.capacity: 100000
    optimizer.lr: 5.0e-4
    target_update.period: 1000
    exploration.decay_steps: 25000
    exploration.end: 0.05
    agent.gamma: 0.99
    budget.stop_score: 250
- why: Tianshou's Optuna-found LunarLander DQN mapped into the space (16 envs, an update per 16 env steps,
    dueling [128,128], n-step 4 -> 5, lr 0.013 -> 2e-3, target every 8000 env steps -> 2500, eps 0.1)
  params:
    env.num_envs: 16
    agent.gradient_steps: 1
    agent.batch_size: 128
    network.hidden_sizes: "[128,128]"
    network.dueling: true
    replay.n_step: 5
    replay.capacity: 100000
    optimizer.lr: 2.0e-3
    target_update.period: 2500
    exploration.decay_steps: 10000
    exploration.end: 0.1
    agent.gamma: 0.99
    budget.stop_score: 250
- why: piece 1's best (trial 0, 2 of 4 solved) with dueling, twice its updates and a margin of 50 to stop
  params:
    env.num_envs: 8
    agent.gradient_steps: 2
    agent.batch_size: 256
    network.hidden_sizes: "[128,128]"
    network.dueling: true
    replay.n_step: 3
    replay.capacity: 200000
    optimizer.lr: 1.03e-3
    target_update.period: 1000
    exploration.decay_steps: 25000
    exploration.end: 0.1
    agent.gamma: 0.99
    budget.stop_score: 250
