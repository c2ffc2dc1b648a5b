"""Sensing and estimate graphs, switching, outages, and the topology manager node."""
