"""MkDocs hook: the reference pages generated from the code at build time (``ridelab.reference``)."""

from __future__ import annotations

from typing import Any


def on_files(files: Any, config: Any) -> Any:
    """Add the generated pages: the command line (from the typer app) and the scenario file (from its schema)."""
    from mkdocs.structure.files import File

    from ridelab.reference import cli_reference, scenario_reference

    for uri, text in (("reference/cli.md", cli_reference()), ("reference/scenario.md", scenario_reference())):
        files.append(File.generated(config, uri, content=text))
    return files
