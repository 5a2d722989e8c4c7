"""Agents: FC-DQN with prioritized replay, the scripted solver, the quotient-MDP agent, options
transfer, and the pipeline functions the scripts call."""
