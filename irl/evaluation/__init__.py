"""Evaluation: metrics, the study runner, the paper's tables and figures."""
