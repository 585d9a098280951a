"""How a run ends other than by reaching its end."""


class RunFailedError(Exception):
    """A node died or never came up: the message names it (and shows its log tail)."""


class InterruptedRunError(Exception):
    """SIGINT or SIGTERM reached the supervisor."""
