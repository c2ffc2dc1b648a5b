"""Studies built on runs: soaks, the network sweep and the theory studies."""
