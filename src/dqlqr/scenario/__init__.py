"""Scenarios: the record of a run's inputs (:mod:`.spec`) and the TOML files they come from
(:mod:`.toml`)."""

from dqlqr.scenario.spec import (
    BUILTIN_SCENARIOS,
    CONTROLLERS,
    PLANTS,
    SCHEMA,
    TRAJECTORIES,
    Scenario,
    build_plant,
    check_finite_metrics,
    paper_scenario,
    reported_metrics,
)
from dqlqr.scenario.toml import load_scenario, scenario_data, scenario_from_data

__all__ = [
    "BUILTIN_SCENARIOS",
    "CONTROLLERS",
    "PLANTS",
    "SCHEMA",
    "TRAJECTORIES",
    "Scenario",
    "build_plant",
    "check_finite_metrics",
    "load_scenario",
    "paper_scenario",
    "reported_metrics",
    "scenario_data",
    "scenario_from_data",
]
