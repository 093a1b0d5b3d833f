"""Evaluation: the normalised error metric and experiments P1-P3."""
