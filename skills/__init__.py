"""Executors of the pick-at / place-at skills: ``kinematic`` (rules only) and ``arm`` (UR5)."""

from skills.executor import Executor, ExecutorError, SkillOutcome
from skills.factory import EXECUTORS, make_executor
from skills.results import FailureReason

__all__ = ["EXECUTORS", "Executor", "ExecutorError", "FailureReason", "SkillOutcome", "make_executor"]
