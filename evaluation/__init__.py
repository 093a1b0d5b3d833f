"""Evaluation: the normalised error metric, the oracle floor and the experiments P1, P2, P3 and P3B."""
