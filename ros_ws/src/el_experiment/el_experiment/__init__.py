"""The experiment itself, free of ROS: scenario model and loader, sampled series, the in-process
reference run, the paper's claims and metrics, and the gain theory.

Imports numpy, networkx, PyYAML and el_core only; el_analysis and el_bringup build on it, nothing
here imports them.
"""
