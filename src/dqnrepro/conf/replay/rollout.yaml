# No replay memory: the last rollout of every env (PQN, Gallici et al. 2024), learned over and dropped.
# A rollout is num_steps steps of each of the agent's env.num_envs envs; its learning phase is
# update_epochs passes over it, each a fresh permutation cut into num_minibatches minibatches (of
# num_steps x env.num_envs / num_minibatches transitions). This store, not agent.train_every /
# batch_size / gradient_steps / learning_starts, says when and how much an agent learns (learner=pqn).
_target_: dqnrepro.rollout.RolloutStore
num_steps: 128       # steps of each env per rollout
update_epochs: 4     # passes over a rollout
num_minibatches: 4   # minibatches per pass
