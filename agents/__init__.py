"""Learners: the FC-DQN with prioritized replay, the quotient-MDP agent, options transfer, the
scripted solver, and the one episode loop they share (:mod:`agents.episodes`)."""
