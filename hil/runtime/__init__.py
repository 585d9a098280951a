"""Launching and supervising a networked run: the router, the node processes, the start,
health and progress, a clean stop, the run file that ``hil attack`` uses, and the summary."""
