# MinAtar SpaceInvaders (Young & Tian 2019): 10x10 grid, 0/1 channels last; sticky actions (p 0.1) and
# difficulty ramping as in the paper. Needs the optional, GPL-3.0 `minatar` extra.
# MinAtar defines no success threshold: the two scores below are dqnrepro's reference levels, well
# above a uniform random policy (measured here, 50 episodes: mean 4.32, max 12).
_target_: dqnrepro.envs.MinAtarSpec
id: MinAtar/SpaceInvaders-v1      # v1: the game's minimal action set, as the paper's agents use
success_score: 20
solved_score: 40
max_episode_steps: null   # MinAtar's own episode ends
kwargs:
  sticky_action_prob: 0.1
  difficulty_ramping: true
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
