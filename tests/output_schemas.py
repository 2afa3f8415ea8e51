"""The output files' JSON Schemas (docs/reference/schemas): what a test that reads a written file checks it against."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema

SCHEMAS = Path(__file__).resolve().parents[1] / "docs" / "reference" / "schemas"


@cache
def _validator(name: str) -> Any:
    schema = json.loads((SCHEMAS / f"{name}.schema.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def conforms(doc: Any, name: str) -> None:
    """Raise if ``doc`` (a written ``<name>.json``, loaded) breaks its schema, naming the first violation's path."""
    err = next(iter(_validator(name).iter_errors(doc)), None)
    if err is not None:
        raise AssertionError(f"{name}.json breaks its schema at {'/'.join(map(str, err.path))}: {err.message[:300]}")
