# lr annealed linearly from the optimiser's lr to end_factor x lr over every gradient update the budget
# holds (budget.env_steps and the learning schedule count them; PQN anneals to 0, Gallici et al. 2024).
_target_: dqnrepro.learners.linear_over_budget
_partial_: true
end_factor: 0.0
