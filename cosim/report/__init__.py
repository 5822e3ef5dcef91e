"""Reporting a run: metrics, the summary and the table beside the paper, plots."""
