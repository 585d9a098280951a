"""The deterministic simulator: core objects driven on a virtual clock, all agents at once."""
