"""Learning: replay memories, the Q-network, DQN pretraining and EQLM updates."""
