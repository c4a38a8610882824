"""AI players: PPO with ICM curiosity, the MCTS variants, and the playtesting runner."""
