"""The Extreme Q-Learning Machine: the algebra of equations 7-14 and the agent."""
