"""signal_marl: signalised intersections as PettingZoo agents over SUMO."""

from signal_marl import scenarios as _scenarios  # noqa: F401  (registers the built-in scenarios)
from signal_marl.controllers import Controller, ControllerContext, make_controller
from signal_marl.demand import Route
from signal_marl.detectors import DetectorLayout
from signal_marl.diagnostics import DetectorDiagnostics
from signal_marl.environment import EnvConfig, SignalParallelEnv, env, parallel_env
from signal_marl.errors import (
    ActionError,
    ConfigurationError,
    DemandError,
    EnvStateError,
    NetworkBuildError,
    SignalMarlError,
    SimulationError,
    UnknownScenarioError,
)
from signal_marl.evaluation import evaluate
from signal_marl.faults import DetectorFault
from signal_marl.registry import Scenario, pprint_registry, register, registered_ids, spec, unregister
from signal_marl.rewards import PaperWeights, RewardInputs, register_reward
from signal_marl.signals import Phase, SignalPlan, Timings

__version__ = "0.1.0"

__all__ = [
    "ActionError",
    "ConfigurationError",
    "Controller",
    "ControllerContext",
    "DemandError",
    "DetectorDiagnostics",
    "DetectorFault",
    "DetectorLayout",
    "EnvConfig",
    "EnvStateError",
    "NetworkBuildError",
    "PaperWeights",
    "Phase",
    "RewardInputs",
    "Route",
    "Scenario",
    "SignalMarlError",
    "SignalParallelEnv",
    "SignalPlan",
    "SimulationError",
    "Timings",
    "UnknownScenarioError",
    "env",
    "evaluate",
    "make_controller",
    "parallel_env",
    "pprint_registry",
    "register",
    "register_reward",
    "registered_ids",
    "spec",
    "unregister",
]
