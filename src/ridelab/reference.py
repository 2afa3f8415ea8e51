"""The documentation's reference pages, generated from the code so that they cannot drift from it: the command line
from the typer app (`cli_reference`) and the scenario file from its pydantic schema (`scenario_reference`).

`docs/hooks.py` writes them into the site at build time (`mkdocs build`); `tests/test_docs.py` checks that
every command, option, section and key is there.
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel

from ridelab.scenario.keys import _escape, model_table

__all__: list[str] = []  # internal: no public names (see the API reference)

#: The scenario file's sections in reading order, with what each is for.
SECTIONS: dict[str, str] = {
    "vehicle": "the vehicle model and its parameters (a key of another model is an error)",
    "road": "the road: ISO 8608 class or level, speed, the random generator, or a deterministic or measured road",
    "lqr": "the LQ weights on the vehicle's performance outputs and on the force",
    "kalman": "the Kalman filter: sensors, their noise, the gain and the gate",
    "simulation": "step, length, discard and the controllers compared",
    "validation": "the Monte Carlo check of every filter",
    "plant": "the truth plant: linear, or with the actuator's limit and lag, bump stops and tyre lift-off",
    "faults": "one table per faulty sensor (`[faults.<sensor>]`)",
    "controller": "one table per named controller (`[controller.<name>]`); any `[lqr]` or `[kalman]` key may be set "
    "in it for that controller alone",
    "log": "a recorded log and how its columns map to the sensors (`ridelab estimate`, `ridelab identify`)",
}


def scenario_reference() -> str:
    """The scenario file's reference page (markdown): every section and key with its type, default, range and unit,
    from `ridelab.scenario.schema.Scenario`.
    """
    from ridelab.scenario.schema import ControllerSection, FaultSection, Scenario

    out = [
        "# The scenario file",
        "",
        "Generated from the scenario schema (`ridelab.scenario.schema.Scenario`): every key with its type, default, allowed "
        "range "
        "and unit. An unknown section or key, a value of the wrong type or out of range is a one-line error naming "
        "the key, the value and what is allowed (exit status 2 on the command line). `ridelab scenario` prints the "
        "built-in paper scenario with every default filled in.",
        "",
        "| top-level key | type | default | meaning |",
        "|---|---|---|---|",
        f"| `name` | string | `{Scenario.model_fields['name'].default}` | the scenario's name in the outputs |",
    ]
    out.append("")
    for section, what in SECTIONS.items():
        f = Scenario.model_fields[section]
        model: type[BaseModel]
        if section == "faults":
            model = FaultSection
        elif section == "controller":
            model = ControllerSection
        else:
            ann = f.annotation
            assert isinstance(ann, type) and issubclass(ann, BaseModel)
            model = ann
        head = f"[{section}.<sensor>]" if section == "faults" else (
            f"[{section}.<name>]" if section == "controller" else f"[{section}]")  # fmt: skip
        out += [f"## `{head}`", "", f"{what[0].upper()}{what[1:]}.", ""]
        doc = (model.__doc__ or "").strip()
        if doc and section not in ("controller",):
            out += [re.sub(r"\s+", " ", doc.split("\n\n")[0]), ""]
        out += [model_table(model), ""]
    return "\n".join(out)


def _summary(text: str | None) -> str:
    """The first paragraph of a help text, on one line."""
    return re.sub(r"\s+", " ", (text or "").strip().split("\n\n")[0])


def _commands(group: Any, prefix: str) -> list[tuple[str, Any]]:
    """Every command under a click group, sub-groups' commands included, with its full name."""
    out: list[tuple[str, Any]] = []
    for name, cmd in group.commands.items():
        full = f"{prefix} {name}"
        sub = getattr(cmd, "commands", None)
        if sub:
            out += _commands(cmd, full)
        else:
            out.append((full, cmd))
    return out


def cli_reference() -> str:
    """The command line's reference page (markdown): every command with its help, arguments and options, from the
    typer app `ridelab.cli.app`.
    """
    import typer.main

    from ridelab.cli import app

    group: Any = typer.main.get_command(app)  # (a click group: typer's own copy of click, read by duck typing)
    out = [
        "# The command line",
        "",
        "Generated from the command-line app (`ridelab.cli`). Every command takes an optional scenario file (the "
        "built-in paper scenario when absent) and writes into `--out DIR` atomically: a bad input is a one-line "
        "error with exit status 2 and leaves no half-written output.",
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    commands = _commands(group, "ridelab")
    for full, cmd in commands:
        anchor = full.replace(" ", "-")
        out.append(f"| [`{full}`](#{anchor}) | {_escape(_summary(cmd.help))} |")
    out.append("")
    for full, cmd in commands:
        out += [f"## `{full}`", "", (cmd.help or "").strip(), ""]
        args = [p for p in cmd.params if p.param_type_name == "argument"]
        opts = [p for p in cmd.params if p.param_type_name == "option"]
        usage = " ".join([full, *(f"[{a.name.upper()}]" if not a.required else a.name.upper() for a in args if a.name),
                          "[OPTIONS]"])  # fmt: skip
        out += ["```text", usage, "```", ""]
        if args or opts:
            out += ["| argument or option | default | meaning |", "|---|---|---|"]
            for p in [*args, *opts]:
                label = ", ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts]) if p.param_type_name == "option" else (
                    f"`{(p.name or '').upper()}`")  # fmt: skip
                default = p.default
                shown = "-" if default is None or callable(default) else f"`{default}`"
                helptext = getattr(p, "help", None) or ""
                out.append(f"| {label} | {shown} | {_escape(helptext)} |")
            out.append("")
    return "\n".join(out)


#: The functions a user calls first: the API reference's first page, each with an Examples section (run as doctests).
FIRST_CALLS = ("ridelab.scenario.files.load_scenario", "ridelab.scenario.files.parse_scenario",
               "ridelab.scenario.files.builtin", "ridelab.control.scenario.design", "ridelab.pipeline.run",
               "ridelab.control.exact.exact_statistics")  # fmt: skip

#: The API reference: per page, its title, what it covers and the modules it documents (each module's `__all__`,
#: in that order, less what the first page shows; `package.*`: the package's other modules). Every module with public
#: names is on one page (tested).
API_PAGES: tuple[tuple[str, str, str, tuple[str, ...]], ...] = (
    ("api-models", "API: vehicle models",
     "State-space models with named signals, the three vehicles and their parameters, the actuator lag, the nonlinear "
     "truth plant and the road-augmented design models (docs/explanation/vehicles.md).",
     ("ridelab.models.statespace", "ridelab.models.vehicle", "ridelab.models.registry", "ridelab.models.*")),
    ("api-design", "API: design and analysis",
     "The scenario's design, the LQ designs, the Kalman filter, the closed loop and its exact statistics, the "
     "margins and loop transfer recovery, the semi-active laws and the force-weight calibration.",
     ("ridelab.control.scenario", "ridelab.control.controllers", "ridelab.control.lq", "ridelab.control.kalman",
      "ridelab.control.exact", "ridelab.control.analysis", "ridelab.control.*")),
    ("api-roads", "API: roads",
     "The ISO 8608 road model, the profiles drawn from it, the wheel inputs and the continuous road, road events, "
     "measured profiles and their ISO 8608 class and IRI.",
     ("ridelab.roads.spec", "ridelab.roads.profiles", "ridelab.roads.inputs", "ridelab.roads.*")),
    ("api-simulation", "API: simulation and metrics",
     "A run of the closed loops on the compiled kernel, the run's random inputs, sensor faults, the estimator checks "
     "and the ride metrics of a record.",
     ("ridelab.simulation.loop", "ridelab.simulation.draws", "ridelab.simulation.*")),
    ("api-mpc", "API: predictive control",
     "The condensed problem, move blocking, the compiled solver and its checks (`ridelab.mpc`); the scenario's "
     "tables build these through `ridelab.control.scenario`.",
     ("ridelab.mpc.problem", "ridelab.mpc.*")),
    ("api-recorded", "API: recorded data",
     "Logs, the estimator of a log (filter, smoother, road level), the identification of a vehicle from its logs and "
     "logs drawn from ridelab's truth.",
     ("ridelab.recorded.logs", "ridelab.recorded.estimation", "ridelab.recorded.pipeline", "ridelab.recorded.*")),
    ("api-studies", "API: tuning, sweeps and robustness",
     "The weight search with exact statistics, the sensor ranking, parameter sweeps on Dask and the robustness "
     "sweep.",
     ("ridelab.studies.tuning", "ridelab.studies.*")),
    ("api-outputs", "API: runs, files and figures",
     "The pipeline, the scenario schema, the export of a controller, the output files, the figures, the errors "
     "and the command line's entry point.",
     ("ridelab.pipeline", "ridelab.scenario.*", "ridelab.outputs.*", "ridelab.errors", "ridelab.cli")),
)  # fmt: skip


def _directive(name: str, members: list[str] | None = None) -> str:
    if members is None:
        return f"::: {name}\n"
    return f"::: {name}\n    options:\n      members: [{', '.join(members)}]\n"


def api_modules(modules: tuple[str, ...]) -> list[str]:
    """One API page's modules, `package.*` expanded to the package's modules not named before it.

    Parameters
    ----------
    modules : tuple of str
        Module names, or `package.*`.

    Returns
    -------
    list of str
        The module names, in order.
    """
    import importlib
    import pkgutil

    out: list[str] = []
    for mod in modules:
        if mod.endswith(".*"):
            package = importlib.import_module(mod[:-2])
            # (the package's modules with public names: internal ones, `__all__ = []`, have no page)
            out += [m.name for m in pkgutil.iter_modules(package.__path__, f"{mod[:-2]}.")
                    if m.name not in out and not m.ispkg and importlib.import_module(m.name).__all__]
        else:
            out.append(mod)
    return out


def api_pages() -> dict[str, str]:
    """The API reference's pages (markdown), generated from the modules' `__all__`.

    Returns
    -------
    dict of str to str
        Page path under `docs/` (`reference/api.md`, `reference/api-<topic>.md`) to its text.
    """
    import importlib

    first = ["# API: the first calls", "",
             "A scenario goes from its file to its metrics in three calls; the exact statistics of one controller are "
             "a fourth. The first calls are at the package's top, imported when first used (`import ridelab` stays "
             "cheap): `ridelab.load_scenario`, `ridelab.parse_scenario`, `ridelab.run`, `ridelab.analyze`, "
             "`ridelab.design`, `ridelab.estimate` (`ridelab.recorded.pipeline.estimate_log`) and `ridelab.identify` "
             "(`ridelab.recorded.identification.identify_scenario`). The package's folders are the control loop "
             "(`models`, `roads` → `control`, `mpc` → `simulation` → `outputs`; `recorded`, `studies`; see "
             "[the layout](../explanation/kernel.md#the-layout-folders-that-are-the-loop) and [the Python "
             "tutorial](../tutorials/python.md)); the other API pages document every public name, module by module.",
             ""]  # fmt: skip
    first += [_directive(n) for n in FIRST_CALLS]
    pages = {"reference/api.md": "\n".join(first)}
    for uri, title, what, modules in API_PAGES:
        out = [f"# {title}", "", what, ""]
        for mod in api_modules(modules):
            names = [n for n in importlib.import_module(mod).__all__ if f"{mod}.{n}" not in FIRST_CALLS]
            if names:
                out.append(_directive(mod, names))
        pages[f"reference/{uri}.md"] = "\n".join(out)
    return pages
