"""The assembly and troubleshooting POMDPs, their rewards and the factored belief."""

from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, Action, AnyAction, InvalidAction
from causalplan.pomdp.assembly import AssemblyProblem, assembly_problem
from causalplan.pomdp.belief import TIE_BREAKERS, FactoredBelief
from causalplan.pomdp.problem import Environment, Problem, StepOutcome
from causalplan.pomdp.problems import make_problems
from causalplan.pomdp.reward import StepKind, basu_step_reward, paper_step_reward, percent
from causalplan.pomdp.troubleshooting import TroubleshootingProblem, troubleshooting_problem

__all__ = [
    "CONNECT",
    "INSPECT",
    "REPLACE",
    "TIE_BREAKERS",
    "Action",
    "AnyAction",
    "AssemblyProblem",
    "Environment",
    "FactoredBelief",
    "InvalidAction",
    "Problem",
    "StepKind",
    "StepOutcome",
    "TroubleshootingProblem",
    "assembly_problem",
    "basu_step_reward",
    "make_problems",
    "paper_step_reward",
    "percent",
    "troubleshooting_problem",
]

