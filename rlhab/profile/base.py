"""The base of every profile section: frozen, no unknown keys, finite floats, no booleans for numbers."""

from __future__ import annotations

from typing import Any, get_args

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator


def flat_settings(data: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted key -> setting of every field of the sections in `data` (a section, or a dict of
    sections and values), defaults included: `to_dict` leaves the quiet keys out at their defaults."""
    if isinstance(data, dict):
        return {k: v for key, sub in data.items() for k, v in flat_settings(sub, f"{prefix}{key}.").items()}
    if isinstance(data, BaseModel):
        return flat_settings({name: getattr(data, name) for name in type(data).model_fields}, prefix)
    return {prefix[:-1]: data}


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)  # every float finite

    def settings(self) -> dict[str, Any]:
        """Every setting of this section by its dotted key (`flat_settings`)."""
        return flat_settings(self)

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
