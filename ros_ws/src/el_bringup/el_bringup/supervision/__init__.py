"""Supervision: one launcher's nodes from start to end: the supervisor and its phases, the run's
options, the state its files tell, the timeline and events, restarts."""
