"""Metrics, claims, figures and reports from a run or its recording."""
