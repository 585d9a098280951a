"""The scenario file format: parse, validate, explain errors, derive the run's objects."""

from hil.scenario.errors import ScenarioError
from hil.scenario.load import Scenario, load_scenario

__all__ = ["Scenario", "ScenarioError", "load_scenario"]
