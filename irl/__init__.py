"""irl: Maximum Entropy Deep IRL of the docking reward map (features, MDP, network, training)."""
