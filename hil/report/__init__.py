"""Metrics, tables, plots and HTML from a recording (or a simulator trace)."""
