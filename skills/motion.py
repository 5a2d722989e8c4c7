"""Joint-space trajectories: minimum-jerk segments between IK waypoints.

IK is solved only at waypoints; between them the joint targets follow a minimum-jerk profile
(zero velocity and acceleration at both ends), sampled at every physics step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_DURATION = 0.05
"""Shortest segment [s]."""


@dataclass(frozen=True)
class Segment:
    """A minimum-jerk move from ``q0`` to ``q1`` (6,) [rad] over ``duration`` [s]."""

    q0: np.ndarray
    q1: np.ndarray
    duration: float

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint position [rad] and velocity [rad/s] at time ``t`` [s] from the segment start."""
        s = float(np.clip(t / self.duration, 0.0, 1.0))
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.duration
        delta = self.q1 - self.q0
        return self.q0 + pos * delta, vel * delta


def segment(q0: np.ndarray, q1: np.ndarray, speed: float, min_duration: float = MIN_DURATION) -> Segment:
    """A segment whose average speed of the fastest joint is ``speed`` [rad/s]."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    duration = max(float(np.max(np.abs(q1 - q0))) / speed, min_duration)
    return Segment(q0, q1, duration)


def linear_segment(q0: np.ndarray, q1: np.ndarray, duration: float) -> Segment:
    """A minimum-jerk segment of a fixed ``duration`` [s]."""
    return Segment(np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64), max(duration, MIN_DURATION))


@dataclass(frozen=True)
class ConstantSpeedPath:
    """Piecewise-linear joint path through ``waypoints`` (K, 6) [rad] at constant joint speed.

    Used for the guarded descents: the TCP moves at a near-constant Cartesian speed, so the
    first contact happens while moving slowly and steadily.
    """

    waypoints: np.ndarray
    times: np.ndarray

    @classmethod
    def through(cls, waypoints: np.ndarray, cartesian_lengths: np.ndarray, speed: float) -> "ConstantSpeedPath":
        """Path whose piece k takes ``cartesian_lengths[k] / speed`` [s] (lengths [m], speed [m/s])."""
        durations = np.maximum(np.asarray(cartesian_lengths) / speed, 1e-3)
        return cls(np.asarray(waypoints, dtype=np.float64), np.concatenate([[0.0], np.cumsum(durations)]))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint position [rad] and velocity [rad/s] at time ``t`` [s]."""
        t = float(np.clip(t, 0.0, self.duration))
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))
        dt = self.times[k + 1] - self.times[k]
        a = (t - self.times[k]) / dt
        delta = self.waypoints[k + 1] - self.waypoints[k]
        return self.waypoints[k] + a * delta, delta / dt
