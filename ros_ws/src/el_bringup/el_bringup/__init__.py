"""Scenario files, the in-process reference run, the launcher and the command line."""
