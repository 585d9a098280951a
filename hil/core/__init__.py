"""Pure mathematics of the paper: numpy/scipy only, no I/O, no clock, no network.

Every object here is vectorised over agents (leading axis N) so that the simulator runs all
agents at once and a network node runs the same code with N = 1.
"""
