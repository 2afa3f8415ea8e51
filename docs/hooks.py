"""MkDocs hook: the reference pages generated from the code at build time (`ridelab.reference`)."""

from __future__ import annotations

import re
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


_CITATION = re.compile(r"(?<![\w/\"'=.-])docs/((?:[\w-]+/)*[\w-]+)\.md(#[\w-]+)?")


def on_page_content(html: str, page: Any, config: Any, files: Any) -> str:
    """Make the docstrings' citations of the documentation (`docs/explanation/method.md#road`) links on the API pages
    (the tests check that every cited page and anchor exists)."""
    if not page.file.src_uri.startswith("reference/api"):
        return html
    depth = page.file.src_uri.count("/") + 1  # (directory URLs: reference/api-x.md is served at reference/api-x/)

    def link(m: re.Match[str]) -> str:
        target = "../" * depth + ("" if m.group(1) == "index" else m.group(1) + "/") + (m.group(2) or "")
        return f'<a href="{target}">{m.group(0)}</a>'

    return _CITATION.sub(link, html)
