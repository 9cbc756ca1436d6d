"""asv: the harbour, the vessel model, the RRT*+PD expert, the simulator and the dataset."""
