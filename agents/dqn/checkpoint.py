"""The FC-DQN checkpoint format: what a checkpoint holds, writing and reading it, and the checks
that refuse one made for another network or buffer layout.

A checkpoint (:func:`agent_state`) is a ``torch.save``'d dict: ``format`` and ``version``, the
agent's action layout (``spec``) and the config fields that shape the saved tensors
(``structure``), the whole config, both networks, the optimiser, the replay, the counters, the
episode history and the RNG states; everything needed to resume exactly; and what the agent had
cost so far (``spent``: CPU and wall-clock seconds over its sessions; not a value, a cost). A weights file
(:func:`weights_state`) holds the header and the online network only. Files are written
atomically.

The agent is passed in, not imported: :mod:`agents.dqn.agent` imports this module.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch

from agents.dqn.config import CheckpointError, CheckpointMismatchError, DQNConfig
from agents.dqn.network import ActionSpec
from agents.episodes import EpisodeLog
from sim.atomic import atomic_path
from sim.file_header import check_header

CHECKPOINT_FORMAT = "fcdqn-checkpoint"
CHECKPOINT_VERSION = 1

STRUCTURAL_FIELDS = ("grid_hidden", "grid_network", "replay_capacity", "frames_per_transition",
                     "priority_alpha", "optimizer")
"""Config fields that shape the saved tensors; a checkpoint must agree on them."""
NETWORK_FIELDS = ("grid_hidden", "grid_network")
"""The structural fields that shape the network's weights: all that copying weights needs to agree on
(the replay and optimiser fields do not matter when only the weights move)."""


_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(DQNConfig)}


def spec_dict(spec: ActionSpec) -> dict[str, Any]:
    return {"kind": spec.kind, "resolution": spec.resolution, "num_actions": spec.num_actions,
            "grid_size": spec.grid_size}


def structural(config: DQNConfig) -> dict[str, Any]:
    return {name: getattr(config, name) for name in STRUCTURAL_FIELDS}


def _header(agent: Any) -> dict[str, Any]:
    return {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "spec": spec_dict(agent.spec),
            "structure": structural(agent.config)}


# ---------------------------------------------------------------------------------- writing
def agent_state(agent: Any) -> dict[str, Any]:
    """Everything ``agent`` (a DQNAgent) needs to resume exactly."""
    rng_state: dict[str, Any] = {
        "numpy": agent.rng.bit_generator.state,
        "torch": torch.get_rng_state(),
    }
    if agent.device.type == "cuda":
        rng_state["cuda"] = torch.cuda.get_rng_state(agent.device)
    return {
        **_header(agent),
        "config": dataclasses.asdict(agent.config),
        "online": agent.online.state_dict(),
        "target": agent.target.state_dict(),
        "optimizer": agent.optimizer.state_dict(),
        "replay": agent.replay.state_dict(),
        "counters": {"env_steps": agent.env_steps, "grad_steps": agent.grad_steps,
                     "episodes": agent.episodes},
        "history": agent.history.to_dict(),
        "rng": rng_state,
        "spent": agent.spent_seconds(),
    }


def weights_state(agent: Any) -> dict[str, Any]:
    """The header and ``agent``'s online network, without the replay a full checkpoint carries."""
    return {**_header(agent), "online": agent.online.state_dict()}


def save(state: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """``torch.save`` ``state`` atomically (temporary file, fsync, ``os.replace``)."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


# ---------------------------------------------------------------------------------- reading
def read(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A checkpoint or weights file's dict; :class:`CheckpointError` when it is missing, cannot be
    read, is not an FC-DQN checkpoint or has another version."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        # Always to CPU: replay arrays and RNG states must be CPU tensors; module and optimiser
        # loading moves weights to the agent's device.
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise CheckpointError(f"checkpoint {path} could not be read: {exc}") from exc
    check_header(path, ckpt, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointError, "an FC-DQN checkpoint")
    return ckpt


def check_compatible(agent: Any, spec: dict[str, Any], structure: dict[str, Any], source: str,
                     fields: tuple[str, ...] = STRUCTURAL_FIELDS) -> None:
    """Raise :class:`CheckpointMismatchError`, naming the field, when ``spec`` / ``structure`` (of
    a checkpoint, weights or another agent, named by ``source``) differ from ``agent``'s in the
    action layout or in one of ``fields`` (:data:`NETWORK_FIELDS` when only weights are copied)."""
    mine = spec_dict(agent.spec)
    for key in ("kind", "resolution", "num_actions", "grid_size"):
        if spec.get(key) != mine[key]:
            raise CheckpointMismatchError(
                f"checkpoint {source} is incompatible: {key} is {spec.get(key)!r} there but "
                f"{mine[key]!r} here ({spec.get('kind')} {spec.get('resolution')} px, "
                f"{spec.get('num_actions')} actions vs {mine['kind']} {mine['resolution']} px, "
                f"{mine['num_actions']} actions)"
            )
    here = structural(agent.config)
    for key in fields:
        # A field newer than the checkpoint had its default when the checkpoint was written.
        there = structure.get(key, _FIELD_DEFAULTS.get(key))
        if there != here[key]:
            raise CheckpointMismatchError(
                f"checkpoint {source} is incompatible: config.{key} is {there!r} "
                f"there but {here[key]!r} here"
            )


def restore(agent: Any, ckpt: dict[str, Any], source: str) -> None:
    """Load a checkpoint dict (from :func:`read`) into ``agent`` after :func:`check_compatible`;
    hyperparameters other than the structural ones stay the agent's."""
    check_compatible(agent, ckpt["spec"], ckpt["structure"], source)
    agent.online.load_state_dict(ckpt["online"])
    agent.target.load_state_dict(ckpt["target"])
    agent.optimizer.load_state_dict(ckpt["optimizer"])
    agent.replay.load_state_dict(ckpt["replay"])
    counters = ckpt["counters"]
    agent.env_steps = int(counters["env_steps"])
    agent.grad_steps = int(counters["grad_steps"])
    agent.episodes = int(counters["episodes"])
    agent.history = EpisodeLog.from_dict(ckpt["history"])
    agent.rng.bit_generator.state = ckpt["rng"]["numpy"]
    torch.set_rng_state(ckpt["rng"]["torch"])
    if "cuda" in ckpt["rng"] and agent.device.type == "cuda":
        torch.cuda.set_rng_state(ckpt["rng"]["cuda"], agent.device)
    spent = ckpt.get("spent")  # None, or absent in checkpoints written before it was kept: not known
    agent.spent_before = None if spent is None else {"core_s": float(spent["core_s"]), "wall_s": float(spent["wall_s"])}
    agent.restart_clock()
