"""MkDocs hook: the reference pages generated from the code at build time (``ridelab.reference``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


FIGURES = Path(__file__).resolve().parents[1] / "examples" / "data" / "figures"


def on_files(files: Any, config: Any) -> Any:
    """Add the generated pages — the command line (from the typer app) and the scenario file (from its schema) — and
    the measured figures of ``examples/data/figures`` as ``figures/<name>``."""
    from mkdocs.structure.files import File

    from ridelab.reference import cli_reference, scenario_reference

    for uri, text in (("reference/cli.md", cli_reference()), ("reference/scenario.md", scenario_reference())):
        files.append(File.generated(config, uri, content=text))
    for png in sorted(FIGURES.glob("*.png")):
        files.append(File.generated(config, f"figures/{png.name}", abs_src_path=str(png)))
    return files
