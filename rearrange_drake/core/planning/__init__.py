"""Planning: push actions and sampling, the epsilon-greedy policy, ILS, the Planner facade."""

from .actions import Push, PushSampler, velocity_set
from .planner import ALGORITHMS, PlanResult, Planner
from .policy import EpsilonGreedyPolicy, PlanStep, random_action_probability

__all__ = ["ALGORITHMS", "EpsilonGreedyPolicy", "PlanResult", "PlanStep", "Planner", "Push", "PushSampler",
           "random_action_probability", "velocity_set"]
