"""Predictions committed before their outcomes, graded against a campaign's records.

A campaign folder may hold ``predictions.json``: what a trial will do, written and committed
before the trial runs, with the reading it rests on. The report grades each against the trial's
record once it lands (held, failed, or pending while there is none), so a reading of the results
is tested on trials it did not see, and git's history of the file shows each was there first::

    {"predictions": [
      {"id": "4a", "key": "trial/stack3-two_stacks4/t1/options", "claim": "reaches",
       "basis": "its source partition scores 0.959 by share (>= 0.90: every such one transferred)",
       "committed": "2026-12-25T02:32", "commit": "235ed98"}]}

Claims, on a trial's ``steps_to_threshold`` (env steps to its first 80% window; null: never):
``reaches`` (within the budget), ``never`` and ``never_or_after`` (never, or at ``after_steps`` or
later).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sim.errors import PucksError

PREDICTIONS_FILE = "predictions.json"
"""The predictions' file name in a campaign folder."""

CLAIMS = ("reaches", "never", "never_or_after")
"""What a prediction can say about a trial's steps to 80%."""


class PredictionError(PucksError, ValueError):
    """A predictions file that cannot be read: bad JSON, a missing field, an unknown claim."""


@dataclass(frozen=True)
class Prediction:
    """One prediction about one trial, written before the trial ran."""

    id: str
    """Its name in the report (unique in the file)."""
    key: str
    """The trial's record key (``trial/<row>/t<seed>/<method>``)."""
    claim: str
    """One of :data:`CLAIMS`."""
    basis: str
    """The reading it follows from, in a sentence."""
    committed: str
    """When it was committed (ISO date and time, UTC)."""
    commit: str
    """Where to check it came first: the commit that first held it (in prose, for the ones written
    before this file), or the commit it was written on top of (``git log`` of the predictions file
    then shows the commit that added it, before the trial's record)."""
    after_steps: int | None = None
    """For ``never_or_after``: the first step that still counts as 'late' [env steps]."""

    def outcome(self, steps: int | None) -> str:
        """``held`` or ``failed`` for a trial that reached 80% at ``steps`` (None: never)."""
        if self.claim == "reaches":
            held = steps is not None
        elif self.claim == "never":
            held = steps is None
        else:
            held = steps is None or steps >= int(self.after_steps or 0)
        return "held" if held else "failed"


_REQUIRED = ("id", "key", "claim", "basis", "committed", "commit")


def parse_predictions(doc: Any, source: str = "predictions") -> list[Prediction]:
    """The predictions of a parsed ``predictions.json`` (``source`` names it in errors)."""
    entries = doc.get("predictions") if isinstance(doc, dict) else None
    if not isinstance(entries, list):
        raise PredictionError(f"{source}: expected an object with a 'predictions' list")
    out: list[Prediction] = []
    for i, entry in enumerate(entries):
        where = f"{source}: prediction {i}" + (f" ({entry.get('id')!r})" if isinstance(entry, dict) else "")
        if not isinstance(entry, dict):
            raise PredictionError(f"{where}: expected an object, got {entry!r}")
        missing = [f for f in _REQUIRED if not isinstance(entry.get(f), str) or not entry[f]]
        if missing:
            raise PredictionError(f"{where}: missing or empty {', '.join(missing)}")
        unknown = sorted(set(entry) - set(_REQUIRED) - {"after_steps"})
        if unknown:
            raise PredictionError(f"{where}: unknown fields {unknown}")
        if entry["claim"] not in CLAIMS:
            raise PredictionError(f"{where}: claim {entry['claim']!r} is not one of {list(CLAIMS)}")
        after = entry.get("after_steps")
        if (entry["claim"] == "never_or_after") != (after is not None):
            raise PredictionError(f"{where}: after_steps goes with the claim 'never_or_after' and only with it")
        if after is not None and (not isinstance(after, int) or after < 1):
            raise PredictionError(f"{where}: after_steps must be a positive integer, got {after!r}")
        out.append(Prediction(**entry))
    ids = [p.id for p in out]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise PredictionError(f"{source}: prediction ids repeated: {repeated}")
    return out


def load_predictions(folder: Path) -> list[Prediction] | None:
    """The predictions in ``folder/predictions.json``; None where there is no such file."""
    path = Path(folder) / PREDICTIONS_FILE
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise PredictionError(f"{path}: not valid JSON ({err})") from err
    return parse_predictions(doc, str(path))


def grade(predictions: list[Prediction], records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each prediction with its trial's ``steps`` and ``outcome`` (``pending``: no record yet)."""
    by_key = {r["key"]: r for r in records if "key" in r}
    graded = []
    for p in predictions:
        record = by_key.get(p.key)
        steps = None if record is None else record.get("steps_to_threshold")
        graded.append({**asdict(p), "steps": steps, "outcome": "pending" if record is None else p.outcome(steps)})
    return graded


def tally(graded: list[dict[str, Any]]) -> str:
    """``4 held, 1 failed, 10 pending`` (only the outcomes that occur)."""
    counts = {o: sum(g["outcome"] == o for g in graded) for o in ("held", "failed", "pending")}
    return ", ".join(f"{n} {o}" for o, n in counts.items() if n) or "none"


def claim_text(g: dict[str, Any]) -> str:
    """A graded prediction's claim in words."""
    if g["claim"] == "reaches":
        return "80% within the budget"
    if g["claim"] == "never":
        return "never"
    return f"never, or at {g['after_steps']:,} or later"
