"""MkDocs hook: the reference pages generated from the code at build time (``ridelab.reference``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


FIGURES = Path(__file__).resolve().parents[1] / "examples" / "data" / "figures"


def on_files(files: Any, config: Any) -> Any:
    """Add the generated pages — the command line (from the typer app), the scenario file (from its schema), the API
    reference (from the modules' `__all__`) — and
    the measured figures of ``examples/data/figures`` as ``figures/<name>``."""
    from mkdocs.structure.files import File

    from ridelab.reference import api_pages, cli_reference, scenario_reference

    pages = {"reference/cli.md": cli_reference(), "reference/scenario.md": scenario_reference(), **api_pages()}
    for uri, text in pages.items():
        files.append(File.generated(config, uri, content=text))
    for png in sorted(FIGURES.glob("*.png")):
        files.append(File.generated(config, f"figures/{png.name}", abs_src_path=str(png)))
    return files
