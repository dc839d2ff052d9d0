"""The base of every profile section: frozen, no unknown keys, finite floats, no booleans for numbers."""

from __future__ import annotations

from typing import Any, get_args

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)  # every float finite

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_numbers(cls, v: Any, info: ValidationInfo) -> Any:
        """YAML reads yes/no/true as booleans, which pydantic would quietly take as 1 and 0."""
        ann = cls.model_fields[info.field_name].annotation
        if ann is not bool and bool not in get_args(ann):
            items = v if isinstance(v, (list, tuple)) else [v]
            if any(isinstance(x, bool) for x in items):
                raise ValueError("true/false (YAML also reads yes/no/on/off so) is not allowed here")
        return v
