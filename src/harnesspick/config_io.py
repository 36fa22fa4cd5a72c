"""Reading configuration files (YAML or JSON) into Pydantic models, with errors that name the file and the field.

Bottom layer: imports nothing of harnesspick, so the simulation, the policy and the CLI all load their files the
same way.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

M = TypeVar("M", bound=BaseModel)


class ConfigModel(BaseModel):
    """Base of every harnesspick config model: unknown fields are errors (a typo never passes silently)."""

    model_config = ConfigDict(extra="forbid")


def read_mapping(path: str | Path, what: str) -> dict:
    """The top-level mapping of a YAML or JSON file (``.json`` is read as JSON, anything else as YAML).

    Raises ValueError naming ``what`` and the file when it cannot be read, does not parse, or is not a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read {what} file {path}: {e}") from e
    try:
        raw = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        raise ValueError(f"{what} file {path} is not valid {path.suffix[1:] or 'YAML'}: {e}") from e
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ValueError(f"{what} file {path} must hold a mapping of fields, got {type(raw).__name__}")
    return raw


def describe_validation_error(e: ValidationError) -> str:
    """One line per problem: ``field.path: message``."""
    return "; ".join(f"{'.'.join(str(p) for p in err['loc']) or '<root>'}: {err['msg']}" for err in e.errors())


def validate_mapping(cls: type[M], data: dict, what: str, path: str | Path) -> M:
    """``cls.model_validate(data)``; a ValidationError becomes a ValueError naming the file and each bad field."""
    try:
        return cls.model_validate(data)
    except ValidationError as e:
        raise ValueError(f"invalid {what} file {path}: {describe_validation_error(e)}") from e


def load_config_file(cls: type[M], path: str | Path, what: str) -> M:
    """Read a YAML/JSON file and validate it as ``cls`` (fields left out keep their defaults)."""
    return validate_mapping(cls, read_mapping(path, what), what, path)
