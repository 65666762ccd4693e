"""An example dqnrepro plugin: Munchausen-DQN (``learner=munchausen``) and a chain MDP (``env=chain``)."""
