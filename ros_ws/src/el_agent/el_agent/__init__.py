"""A follower Euler-Lagrange agent: arm simulation, finite-time observer, model-independent controller."""
