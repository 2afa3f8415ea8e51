"""Scenarios in and out: a TOML file or a dict parsed and checked (each failure one line naming the key, the value
and what is allowed), the built-in paper scenario, and a scenario written back as TOML.
"""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, get_args

from pydantic import BaseModel, ValidationError

from ridelab.errors import ScenarioError
from ridelab.scenario.checks import check_scenario
from ridelab.scenario.schema import Scenario

__all__ = [
    "parse_scenario",
    "load_scenario",
    "builtin",
    "builtin_text",
    "to_toml",
]


#: Parts of a pydantic error location that name a union's member, not a key (`gq_n0.constrained-float`).
_UNION_TAGS = re.compile(r"^(constrained-)?(float|int|str|bool)$|^literal\[")


def _format_loc(loc: tuple[int | str, ...]) -> str:
    key = ""
    for part in loc:
        if part == "[key]" or (isinstance(part, str) and _UNION_TAGS.match(part)):
            continue
        if isinstance(part, int):
            key += f"[{part}]"
        else:
            key += ("." if key else "") + part
    return key


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model inside an annotation (`Model`, `Model | None`, `dict[str, Model]`)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        m = _model_of(arg)
        if m is not None:
            return m
    return None


def _allowed(err: Any, model: type[BaseModel], loc: tuple[int | str, ...]) -> str:
    kind = err["type"]
    if kind == "extra_forbidden":
        parent: Any = model
        for part in loc[:-1]:
            if isinstance(part, str) and parent is not None and part in getattr(parent, "model_fields", {}):
                parent = _model_of(parent.model_fields[part].annotation)
        keys = sorted(parent.model_fields) if parent is not None else []
        return "unknown key" + (f"; allowed keys: {', '.join(keys)}" if keys else "")
    if kind in ("model_type", "dict_type"):
        return "must be a TOML table, e.g. [" + _format_loc(loc) + "]"
    msg = str(err["msg"])
    msg = msg.replace("Input should be", "must be").replace("List should have", "must have").replace("Value error, ", "")
    unit = None
    parent = model
    for part in loc:
        fields = getattr(parent, "model_fields", {})
        if isinstance(part, str) and part in fields:
            unit = fields[part].description
            ann = fields[part].annotation
            parent = _model_of(ann)
    return f"{msg} ({unit})" if unit else msg


def parse_scenario(data: dict[str, Any]) -> Scenario:
    """Validate a scenario mapping (as read from TOML).

    The mapping has the scenario file's sections and keys (docs/reference/scenario.md); what it leaves out takes its
    default.

    Parameters
    ----------
    data : dict
        The scenario's sections and keys.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        On the first bad key: unknown key, wrong type, value out of range, or an inconsistent combination (see
        `check_scenario`).

    Examples
    --------
    >>> sc = parse_scenario({"road": {"iso_class": "D"}, "simulation": {"controllers": ["passive", "lqg"]}})
    >>> sc.road.iso_class, sc.simulation.dt
    ('D', 0.001)
    """
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        value = err.get("input")
        if err["type"] == "missing":
            value = None
        raise ScenarioError(_format_loc(loc), value, _allowed(err, Scenario, loc)) from None
    check_scenario(sc)
    return sc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Every key is checked: its type, its range and its combination with the others (docs/reference/scenario.md).

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    Scenario
        The validated scenario, every default filled in.

    Raises
    ------
    ScenarioError
        If the file is missing, unreadable or not TOML, or any key is bad.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
    >>> _ = f.write_text('[road]\\niso_class = "D"\\nspeed_kmh = 50.0\\n', encoding="utf-8")
    >>> load_scenario(f).road.speed_kmh
    50.0
    """
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError("scenario", str(p), "file not found") from None
    except IsADirectoryError:
        raise ScenarioError("scenario", str(p), "is a directory, expected a TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError("scenario", str(p), f"cannot be read as UTF-8 text ({exc.__class__.__name__})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("scenario", str(p), f"not valid TOML ({exc})") from None
    road = data.get("road")
    if isinstance(road, dict) and isinstance(road.get("file"), str) and not Path(road["file"]).is_absolute():
        data["road"] = {**road, "file": str(p.parent / road["file"])}  # a measured track beside the scenario file
    log = data.get("log")
    if isinstance(log, dict) and isinstance(log.get("file"), str | list):  # logs beside the scenario file too
        files = log["file"]
        near = [str(p.parent / f) if isinstance(f, str) and not Path(f).is_absolute() else f
                for f in (files if isinstance(files, list) else [files])]  # fmt: skip
        data["log"] = {**log, "file": near if isinstance(files, list) else near[0]}
    return parse_scenario(data)


def builtin_text() -> str:
    """The built-in paper scenario, as TOML text.

    Returns
    -------
    str
        The text of `ridelab scenario show`.
    """
    return resources.files("ridelab.scenario").joinpath("paper-e30.toml").read_text(encoding="utf-8")


def builtin() -> Scenario:
    """The built-in paper scenario: the special vehicle's half car on an ISO 8608 class-E road at 30 km/h.

    Returns
    -------
    Scenario
        The scenario of `ridelab run` without a file (`ridelab scenario show` prints it).

    Examples
    --------
    >>> builtin().simulation.controllers
    ['passive', 'lqr', 'lqg', 'lqg_robust']
    """
    return parse_scenario(tomllib.loads(builtin_text()))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(sc: Scenario, header: str = "") -> str:
    """A scenario as a TOML file that `load_scenario` reads back to the same scenario (keys left unset stay unset).

    Parameters
    ----------
    sc : Scenario
        The scenario.
    header : str
        Comment lines to start the file with.

    Returns
    -------
    str
        The TOML text.
    """
    data = sc.model_dump(exclude_none=True)
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    lines += [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]

    def table(name: str, body: dict[str, Any]) -> None:
        scalars = {k: v for k, v in body.items() if not isinstance(v, dict)}
        lines.append("")
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in body.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for k, v in data.items():
        if isinstance(v, dict):
            if k in ("controller", "faults"):
                for sub, body in v.items():
                    table(f"{k}.{sub}", body)
            else:
                table(k, v)
    return "\n".join(lines) + "\n"
