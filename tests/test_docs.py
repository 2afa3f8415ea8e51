"""The documentation (docs/, mkdocs.yml): the generated reference pages hold every command, option, section and key;
the tutorials' code runs; the public examples run as doctests; the site's navigation names only pages that exist."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest
import typer.main

from ridelab.cli import app
from ridelab.mpc import problem as mpc
from ridelab.reference import FIRST_CALLS, SECTIONS, _commands, cli_reference, scenario_reference
from ridelab.scenario.schema import ControllerSection, FaultSection, Scenario

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_cli_reference_has_every_command_and_option() -> None:
    page = cli_reference()
    commands = _commands(typer.main.get_command(app), "ridelab")
    assert len(commands) >= 12
    for full, cmd in commands:
        assert f"## `{full}`" in page, full
        for p in cmd.params:
            if p.param_type_name == "option":
                assert f"`{p.opts[0]}`" in page, (full, p.opts)


def test_scenario_reference_has_every_section_and_key_with_its_unit() -> None:
    page = scenario_reference()
    assert set(SECTIONS) == set(Scenario.model_fields) - {"name"}
    for section, f in Scenario.model_fields.items():
        if section == "name":
            continue
        model = FaultSection if section == "faults" else ControllerSection if section == "controller" else f.annotation
        assert model is not None and hasattr(model, "model_fields")
        part = page.split(f"## `[{section}")[1].split("\n## ")[0]  # (the same key may be in two sections)
        for key, field in model.model_fields.items():
            row = next((line for line in part.splitlines() if line.startswith(f"| `{key}` |")), None)
            assert row is not None, (section, key)
            assert field.description, (section, key)  # every key says what it is and in which unit
            assert field.description.split(" ")[0].replace("|", "\\|") in row, (section, key, row)
    # ranges come from the schema's constraints
    assert "| `speed_kmh` | number | `30.0` | > 0 | km/h |" in page
    assert re.search(r"\| `horizon` \| integer \| absent \| >= 1, <= 500 \|", page)


def test_public_examples_run_as_doctests() -> None:
    result = doctest.testmod(mpc, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 1 and result.failed == 0


def _python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)


def test_every_page_the_site_names_exists_and_every_tutorial_block_runs() -> None:
    nav = (DOCS.parent / "mkdocs.yml").read_text(encoding="utf-8")
    from ridelab.reference import api_pages

    # (written by docs/hooks.py at build time)
    generated = {"reference/cli.md", "reference/scenario.md", *api_pages()}
    pages = re.findall(r":\s+([\w/.-]+\.md)\s*$", nav, flags=re.M)
    assert pages and "index.md" in pages
    for p in pages:
        assert p in generated or (DOCS / p).is_file(), p
    # a page's blocks run in order in one namespace, as its reader runs them (a notebook-like page builds on its
    # earlier cells)
    by_page = {page: _python_blocks(page) for d in ("tutorials", "how-to") for page in sorted((DOCS / d).glob("*.md"))}
    assert sum(map(len, by_page.values())) >= 10
    import os

    here = os.getcwd()
    os.chdir(DOCS.parent)  # (the pages' paths are the repository's)
    try:
        for page, blocks in by_page.items():
            namespace: dict[str, object] = {}
            for block in blocks:
                exec(compile(block, str(page), "exec"), namespace)  # (the page's own code)
    finally:
        os.chdir(here)


@pytest.mark.parametrize("page", sorted(f"{p.parent.name}/{p.name}" for d in ("how-to", "tutorials")
                                         for p in (DOCS / d).glob("*.md")))  # fmt: skip
def test_how_to_pages_name_only_keys_the_schema_has(page: str) -> None:
    # a TOML block in a guide uses only keys of the scenario schema (a renamed key would leave the guide wrong)
    text = (DOCS / page).read_text(encoding="utf-8")
    keys = set()
    for sec, f in Scenario.model_fields.items():
        model = FaultSection if sec == "faults" else ControllerSection if sec == "controller" else f.annotation
        keys |= set(getattr(model, "model_fields", {}))
    for block in re.findall(r"```toml\n(.*?)```", text, flags=re.S):
        if block.startswith("# a sweep file"):  # (a sweep file's own keys; its parameters are dotted scenario keys)
            continue
        for line in block.splitlines():
            m = re.match(r"\s*([a-z_0-9]+)\s*=", line)
            if m:
                assert m.group(1) in keys, (page, m.group(1))


def test_the_code_cites_pages_of_the_repository_that_exist() -> None:
    # the method lives in the repository: the code cites docs pages (and their sections), never a file outside it
    src = Path(__file__).resolve().parents[1] / "src" / "ridelab"
    text = "\n".join(p.read_text(encoding="utf-8") for p in src.rglob("*.py"))
    text += "\n".join(p.read_text(encoding="utf-8") for p in src.rglob("*.toml"))
    assert not re.search(r"\bSPEC (section )?\d", text)
    cited = set(re.findall(r"docs/([\w/-]+\.md)(?:#([\w-]+))?", text))
    assert len({page for page, _ in cited}) >= 6
    generated = {"reference/cli.md", "reference/scenario.md"}
    for page, anchor in cited:
        assert page in generated or (DOCS / page).is_file(), page
        if anchor:
            headings = (DOCS / page).read_text(encoding="utf-8")
            assert f"{{#{anchor}}}" in headings or re.search(rf"^#+ .*{anchor.replace('-', '.')}", headings, re.M | re.I), (
                page, anchor)


def test_a_verdict_says_why() -> None:
    # the words the tool shows are documentation too: a failed check names the statistic, and a recovered filter's
    # over-stated uncertainty is by design
    from ridelab.outputs.document import consistency_reason

    c = {"consistent": False, "nees_mean": 9.0, "nees_band": [8.1, 12.1], "nis_mean": 3.95, "nis_band": [4.58, 7.61],
         "whiteness_max": 0.001, "whiteness_bound_family": 0.0028}  # fmt: skip
    recovered = {"design": {"ltr": {"level": 2239.0}}}
    assert consistency_reason(recovered, c) == ("NIS 3.95 below its band's 4.58: by design — loop transfer recovery "
                                                "adds fictitious actuator noise to the filter, so it over-states its "
                                                "uncertainty")  # fmt: skip
    assert consistency_reason({"design": {}}, c) == "NIS 3.95 below its band's 4.58"
    high = {**c, "nis_mean": 9.0}
    assert "above its band's 7.61" in consistency_reason(recovered, high)
    assert "by design" not in consistency_reason(recovered, high)  # (too confident is no design)
    assert consistency_reason(recovered, {**c, "consistent": True}) == ""


#: Injected into every page but the home page: the search worker is a no-op there (its messages are never answered).
NO_SEARCH_WORKER = """<script>window.Worker = function () { this.postMessage = function () {};
  this.addEventListener = function () {}; this.terminate = function () {}; };</script>"""

#: Injected into every page of a copy of the built site (the test's only script): each page reports its console
#: errors, uncaught errors and undecoded images to the page that frames it.
PAGE_PROBE = """<script>
(function () {
  var errs = [];
  window.addEventListener("error", function (e) {
    var t = e.target || {};
    errs.push("error: " + (e.message || t.src || t.href || (t.tagName + " " + (t.outerHTML || "").slice(0, 120))));
  }, true);
  var _err = console.error; console.error = function () { errs.push("console: " + Array.from(arguments).join(" "));
    _err.apply(console, arguments); };
  window.addEventListener("load", function () {
    setTimeout(function () {
      var imgs = Array.from(document.images);
      var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).map(function (i) { return i.src; });
      top.__results = top.__results || {};
      top.__results[location.pathname] = {images: imgs.length, undecoded: bad, errors: errs};
    }, 300);
  });
})();
</script>"""


def test_built_site_loads_in_chromium_without_errors(tmp_path: Path) -> None:
    import functools
    import http.server
    import json
    import shutil
    import subprocess
    import threading

    mkdocs = shutil.which("mkdocs")
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if mkdocs is None or exe is None:
        pytest.skip("needs mkdocs (the docs extra) and Chromium (.ci/run installs both)")
    site = tmp_path / "site"
    subprocess.run([mkdocs, "build", "--strict", "--quiet", "--site-dir", str(site)], cwd=DOCS.parent, check=True,
                   capture_output=True, env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})  # fmt: skip
    index = json.loads((site / "search" / "search_index.json").read_text(encoding="utf-8"))
    assert len(index["docs"]) > 50  # the search index exists and holds the pages' sections
    pages = sorted(p.relative_to(site).as_posix() for p in site.rglob("index.html"))
    assert len(pages) >= 15
    # the API pages' links to the documentation the docstrings cite (docs/hooks.py) land on a page and its anchor
    cited = 0
    for api in site.glob("reference/api*/index.html"):
        for href in re.findall(r'<a href="(\.\./[^"]*)">docs/', api.read_text(encoding="utf-8")):
            path, _, anchor = href.partition("#")
            target = (api.parent / path / "index.html").resolve()
            assert target.is_file(), (api, href)
            assert not anchor or f'id="{anchor}"' in target.read_text(encoding="utf-8"), (api, href)
            cited += 1
    assert cited >= 20
    for p in pages:
        f = site / p
        # (the home page builds the search index in its worker; the others skip building it again: 37 builds of a
        # 0.5 MB index were half of the browser's time)
        probe = PAGE_PROBE if p == "index.html" else NO_SEARCH_WORKER + PAGE_PROBE
        f.write_text(f.read_text(encoding="utf-8").replace("<head>", "<head>" + probe, 1), encoding="utf-8")
    frames = "".join(f'<iframe src="/{p}" width="1200" height="900"></iframe>' for p in pages)
    (site / "__probe.html").write_text(
        "<html><body>" + frames + "<pre id='probe'></pre><script>window.addEventListener('load', function () {"
        "setTimeout(function () { document.getElementById('probe').textContent = JSON.stringify(window.__results || {});"
        "}, 2000); });</script></body></html>", encoding="utf-8")  # fmt: skip
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))

    class Quiet(http.server.ThreadingHTTPServer):
        def handle_error(self, request: object, client_address: object) -> None:  # (a closed connection: not ours)
            pass

    server = Quiet(("127.0.0.1", 0), handler)
    server.RequestHandlerClass.log_message = lambda *a, **k: None  # type: ignore[method-assign]
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/__probe.html"
        dom = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                              "--virtual-time-budget=30000", "--dump-dom", url],
                             capture_output=True, text=True, timeout=180, check=True).stdout  # fmt: skip
    finally:
        server.shutdown()
        server.server_close()
    m = re.search(r"<pre id=\"probe\">(.*?)</pre>", dom, flags=re.S)
    assert m is not None, dom[-2000:]
    import html as html_mod

    results = json.loads(html_mod.unescape(m.group(1)))
    assert len(results) == len(pages), sorted(set(f"/{p}" for p in pages) - set(results))
    images = 0
    for path, r in results.items():
        assert not r["errors"], (path, r["errors"])
        assert not r["undecoded"], (path, r["undecoded"])
        images += r["images"]
    assert images >= 5  # the measured figures are on their pages


def test_every_json_output_has_a_valid_schema() -> None:
    import json

    import jsonschema

    names = {p.name.split(".")[0] for p in (DOCS / "reference" / "schemas").glob("*.schema.json")}
    assert names >= {"metrics", "robustness", "tune", "estimate", "road", "identified"}
    for n in names:
        schema = json.loads((DOCS / "reference" / "schemas" / f"{n}.schema.json").read_text(encoding="utf-8"))
        jsonschema.Draft202012Validator.check_schema(schema)
    outputs = (DOCS / "reference" / "outputs.md").read_text(encoding="utf-8")
    assert all(f"schemas/{n}.schema.json" in outputs for n in names)


def _modules() -> list[str]:
    import importlib
    import pkgutil

    import ridelab

    names = [m.name for m in pkgutil.walk_packages(ridelab.__path__, "ridelab.")
             if not m.ispkg and not m.name.endswith("__main__")]  # fmt: skip
    for n in names:
        importlib.import_module(n)
    return names


def _public() -> list[str]:
    import importlib
    import inspect

    out = []
    for mod in _modules():
        m = importlib.import_module(mod)
        out += [f"{mod}.{k}" for k in m.__all__ if inspect.isfunction(getattr(m, k)) or inspect.isclass(getattr(m, k))]
    return out


#: The public API: every module's `__all__` (its functions and classes), numpydoc-validated. The functions a user
#: calls first (`ridelab.reference.FIRST_CALLS`) need an Examples section too (run as doctests below).
PUBLIC = _public()
#: The allow-list: no See Also sections (SA01) nor extended summaries everywhere (ES01); Examples (EX01) only where
#: FIRST_CALLS does not require them.
ALLOWED = {"SA01", "ES01", "EX01"}


def test_every_module_declares_its_public_names() -> None:
    """A module's `__all__` is its public API: declared everywhere, names defined there, and every module with public
    names documented on an API page of the reference."""
    import importlib

    from ridelab.reference import API_PAGES, api_modules

    on_pages = {m for *_, mods in API_PAGES for m in api_modules(mods)}
    assert len(PUBLIC) > 250
    for mod in _modules():
        m = importlib.import_module(mod)
        assert isinstance(getattr(m, "__all__", None), list), mod
        for k in m.__all__:
            assert getattr(getattr(m, k), "__module__", mod) == mod, f"{mod}.{k} is re-exported"
        assert (mod in on_pages) == bool(m.__all__), mod


@pytest.mark.parametrize("name", PUBLIC)
def test_public_docstrings_are_numpydoc(name: str) -> None:
    from numpydoc.validate import validate

    errors = [(code, msg) for code, msg in validate(name)["errors"]
              if code not in ALLOWED or (code == "EX01" and name in FIRST_CALLS)]  # fmt: skip
    assert not errors, errors
    # one parameter (and one returned value) per entry, each with its type
    import importlib
    import inspect

    from numpydoc.docscrape import ClassDoc, FunctionDoc

    obj = getattr(importlib.import_module(name.rsplit(".", 1)[0]), name.rsplit(".", 1)[1])
    doc = ClassDoc(obj) if inspect.isclass(obj) else FunctionDoc(obj)
    assert all("," not in e.name for e in doc["Parameters"]), [e.name for e in doc["Parameters"]]
    assert all("," not in e.name and e.type for e in doc["Returns"]), [(e.name, e.type) for e in doc["Returns"]]


def test_scenario_sections_document_their_keys() -> None:
    """The sections' Parameters are generated from the schema: every key, with its description."""
    from numpydoc.docscrape import ClassDoc

    from ridelab.scenario.schema import Scenario, VehicleSection

    for cls in (Scenario, VehicleSection):
        params = {p.name: p for p in ClassDoc(cls)["Parameters"]}
        assert set(params) == set(cls.model_fields)
        assert all(p.desc and p.type for p in params.values())


@pytest.mark.parametrize("module", sorted({n.rsplit(".", 1)[0] for n in FIRST_CALLS}))
def test_first_calls_examples_run(module: str) -> None:
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted >= 1


def test_every_measured_figure_is_listed_with_the_command_that_draws_it() -> None:
    table = (DOCS / "explanation" / "figures.md").read_text(encoding="utf-8")
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| \[`([\w.]+\.png)`\][^|]*\|[^|]*\| `([^`]+)`", table, flags=re.M)}
    pngs = {p.name for p in (DOCS.parent / "examples" / "data" / "figures").glob("*.png")}
    assert pngs and pngs == set(rows), pngs ^ set(rows)
    assert all(cmd.startswith(("ridelab ", "python ")) for cmd in rows.values()), rows


def test_the_outputs_page_names_every_key_of_every_schema() -> None:
    # the reference describes each JSON file's keys: every top-level key its schema fixes is named on the page
    import json

    page = (DOCS / "reference" / "outputs.md").read_text(encoding="utf-8")
    for f in sorted((DOCS / "reference" / "schemas").glob("*.schema.json")):
        keys = json.loads(f.read_text(encoding="utf-8")).get("properties", {})
        missing = [k for k in keys if f"`{k}`" not in page]
        assert keys and not missing, (f.name, missing)


def _shell_commands() -> list[tuple[str, str]]:
    """Every `ridelab ...` command in a shell block of the README, the home page, the tutorials and the guides."""
    pages = [DOCS.parent / "README.md", DOCS / "index.md", *sorted((DOCS / "tutorials").glob("*.md")),
             *sorted((DOCS / "how-to").glob("*.md"))]  # fmt: skip
    out = []
    for page in pages:
        for block in re.findall(r"```(?:bash|sh|console)\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S):
            for line in block.splitlines():
                for part in line.split("#")[0].split("&&"):
                    part = part.strip().rstrip("&").strip()
                    if part.startswith("ridelab"):
                        out.append((page.name, part))
    return out


def _parse_command(args: list[str]) -> None:
    """Parse a command line as `ridelab` would (options, types, choices), without running it."""
    command = typer.main.get_command(app)
    path = ["ridelab"]
    while hasattr(command, "commands"):
        path.append(args[0])
        command, args = command.commands[args[0]], args[1:]
    command.make_context(" ".join(path), list(args))


def test_every_command_the_pages_show_parses_and_its_example_files_exist() -> None:
    # the shell blocks are run by their reader: every `ridelab` line names a command and options that exist, with
    # values of the right type, and the example files it names are in the repository (running them all is
    # tests/test_cli.py's, on smaller runs)
    import shlex

    commands = _shell_commands()
    assert len(commands) >= 15
    for page, line in commands:
        args = shlex.split(line)[1:]
        _parse_command(args)
        for a in args:
            if a.startswith("examples/"):
                assert (DOCS.parent / a).exists(), (page, line, a)
    with pytest.raises(Exception, match="No such option"):  # (the check can fail: a renamed option)
        _parse_command(["run", "--no-such-option"])

