"""Executors of the pick-at / place-at skills: ``kinematic`` (rules only) and ``arm`` (UR5)."""

from skills.executor import EXECUTORS, Executor, ExecutorError, SkillOutcome, make_executor

__all__ = ["EXECUTORS", "Executor", "ExecutorError", "SkillOutcome", "make_executor"]
