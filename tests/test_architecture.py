"""The house: packages by job, an acyclic import graph, cheap imports and the first calls at the top (issue 27)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "ridelab"
#: A module reads in one sitting: at most this many lines ...
MAX_LINES = 700
#: ... unless it does one job that does not split by job (then at most `MAX_ONE_JOB` lines): its job.
ONE_JOB = {
    "ridelab.outputs.plots": "the figures: one function a figure, the only module that imports matplotlib",
    "ridelab.cli": "the command line: one thin function a command",
}
MAX_ONE_JOB = 900


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Every ridelab module's ridelab imports, function-level ones included (from the source, not by importing); those
    under `if TYPE_CHECKING:` never run and are left out."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps: set[str] = set()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        # (imports under `if TYPE_CHECKING:` are for the type checker alone: they never run)
        type_only = {id(n) for top in ast.walk(tree) if isinstance(top, ast.If) and "TYPE_CHECKING" in ast.unparse(top.test)
                     for n in ast.walk(top)}
        for node in ast.walk(tree):
            if id(node) in type_only:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, *([node.module] if node.module else [])])
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            for t in targets:
                # `import a.b.c` imports a, a.b and a.b.c: the deepest ridelab module named is the edge
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of `graph` as the list of its modules (first = last), or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                return [*path[path.index(w):], w]
            if w not in state and (c := visit(w)):
                return c
        state[v] = 2
        path.pop()
        return None

    for v in sorted(graph):
        if v not in state and (c := visit(v)):
            return c
    return None


def test_find_cycle_names_a_cycle_and_passes_a_tree() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_import_graph_is_acyclic() -> None:
    graph = import_graph()
    assert len(graph) > 60 and "ridelab.control.kalman" in graph["ridelab.control.scenario"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_folders_are_the_loop() -> None:
    rooms = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert rooms == {"scenario", "models", "roads", "control", "mpc", "simulation", "recorded", "studies", "outputs"}
    assert (PACKAGE / "simulation" / "kernels" / "__init__.py").exists()
    top = sorted(p.stem for p in PACKAGE.glob("*.py"))
    assert len(top) <= 14, top  # the schema, the pipeline, the errors, the command line and their helpers


def test_every_module_reads_in_one_sitting() -> None:
    sizes = {_module_name(p): len(p.read_text(encoding="utf-8").splitlines()) for p in PACKAGE.rglob("*.py")}
    long = {m: n for m, n in sizes.items() if n > (MAX_ONE_JOB if m in ONE_JOB else MAX_LINES)}
    assert not long, long
    assert all(sizes[m] > MAX_LINES for m in ONE_JOB)  # (an exception no longer needed is taken off the list)


def test_only_the_plots_import_matplotlib() -> None:
    graph_free = [_module_name(p) for p in PACKAGE.rglob("*.py") if "matplotlib" in p.read_text(encoding="utf-8")
                  and any(isinstance(n, (ast.Import, ast.ImportFrom)) and "matplotlib" in ast.unparse(n)
                          for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))))]
    assert graph_free == ["ridelab.outputs.plots"]


def _loaded_by(argv: list[str]) -> set[str]:
    """The heavy modules loaded by `ridelab ARGV` in a fresh interpreter (the command's own output discarded)."""
    code = (
        "import sys, runpy, json, io, contextlib\n"
        f"sys.argv = ['ridelab', *{argv!r}]\n"
        "buf = io.StringIO()\n"
        "try:\n"
        "    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):\n"
        "        from ridelab.cli import main; main()\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(json.dumps(sorted(m for m in ('numba', 'matplotlib', 'llvmlite') if m in sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(ast.literal_eval(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("argv", [["--help"], ["scenario", "show"], ["analyze", "--no-figures", "--out", "{tmp}"]])
def test_commands_that_neither_draw_nor_simulate_load_neither_numba_nor_matplotlib(argv: list[str], tmp_path: Path) -> None:
    assert _loaded_by([a.replace("{tmp}", str(tmp_path)) for a in argv]) == set()


def test_the_check_sees_numba_when_a_command_simulates(tmp_path: Path) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text("[simulation]\nduration = 1.0\ndiscard = 0.1\n[validation]\nenabled = false\n", encoding="utf-8")
    assert "numba" in _loaded_by(["run", str(sc), "--no-figures", "--out", str(tmp_path / "o")])


def test_import_ridelab_is_cheap_and_the_first_calls_are_at_the_top() -> None:
    code = ("import sys, ridelab; print(sorted(m for m in ('numpy', 'scipy', 'pydantic', 'numba') if m in sys.modules)); "
            "import ridelab.pipeline as p, ridelab.scenario.files as c, ridelab.control.scenario as d; "
            "import ridelab.recorded.pipeline as rp, ridelab.recorded.identification as i; "
            "print(ridelab.run is p.run, ridelab.analyze is p.analyze, ridelab.load_scenario is c.load_scenario, "
            "ridelab.parse_scenario is c.parse_scenario, ridelab.design is d.design, ridelab.estimate is rp.estimate_log, "
            "ridelab.identify is i.identify_scenario)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[0] == "[]"
    assert out[1] == " ".join(["True"] * 7)


def test_a_first_call_runs_from_the_top(tmp_path: Path) -> None:
    import ridelab

    sc = tmp_path / "s.toml"
    sc.write_text("[simulation]\ncontrollers = [\"passive\", \"lqr\"]\n", encoding="utf-8")
    res = ridelab.analyze(ridelab.load_scenario(sc))
    assert set(res.metrics["controllers"]) == {"passive", "lqr"}
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = ridelab.nothing  # type: ignore[attr-defined]


def test_the_readme_python_block_runs_from_the_top_and_prints_its_comment() -> None:
    import contextlib
    import io
    import re

    text = (SRC.parent / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S)
    assert block is not None and "import ridelab\n" in block.group(1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block.group(1), "README.md", "exec"), {})
    assert out.getvalue().strip() == "-35.36"
