"""Config dataclasses as plain values, stable as configs grow.

Campaign records carry a fingerprint of the configs that made them. A field added later with a
default that keeps the old behaviour would change every fingerprint and orphan every record; such
a field is declared ``field(default=..., metadata={OMIT_AT_DEFAULT: True})`` and is left out of
:func:`config_values` while it holds that default, so the records made before it stay valid and
any run that sets it gets a fingerprint of its own.
"""

from __future__ import annotations

import dataclasses
from typing import Any

OMIT_AT_DEFAULT = "omit_at_default"
"""Field-metadata key: leave the field out of :func:`config_values` while it equals its default."""


def config_values(obj: Any) -> Any:
    """``obj`` with every dataclass turned into a dict of its fields (recursively, as
    :func:`dataclasses.asdict`), less the :data:`OMIT_AT_DEFAULT` fields at their defaults."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.metadata.get(OMIT_AT_DEFAULT) and f.default is not dataclasses.MISSING and value == f.default:
                continue
            out[f.name] = config_values(value)
        return out
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):  # a namedtuple, as dataclasses.asdict
        return type(obj)(*(config_values(v) for v in obj))
    if isinstance(obj, (list, tuple)):
        return type(obj)(config_values(v) for v in obj)
    if isinstance(obj, dict):
        return {k: config_values(v) for k, v in obj.items()}
    return obj
