"""mpc: the learned reward as a differentiable cost field inside a CasADi NMPC."""
