"""Experiment runners: studies, searches, Pareto maps and the one-body search, each over one `Checkpoint`."""
