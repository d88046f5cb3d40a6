"""Evaluation: simulations, campaigns, metrics, reports and plots."""
