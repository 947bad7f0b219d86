"""The house's layers: a room of `knee_ctl` imports only rooms below it (imports inside
functions included). The arrows that still point up or sideways are listed by name below, so
the list can only shrink: a new one fails this test, and so does one that has gone (take it
off the list). docs/architecture.md draws the same layers."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "knee_ctl"

#: Bottom to top. A room may import the rooms of lower layers.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("wire", "constraint", "arm", "scenarios", "data"),  # messages, geometry, the arm's model: no knee_ctl below them
    ("config",),  # the scenario: schema, limits, resolved types
    ("peripherals", "strategies", "calibration", "registration"),  # the CAN handpiece; the strategies; the sensor calibration; the bone's registration
    ("control",),  # kinematics, the interpreter, the host cycle
    ("live", "recording"),  # the browser's view; the recording's channels and files
    ("run_folder",),  # what a run leaves: summary, tables, plots, reports
    ("processes",),  # one process per role, the launcher, the lockstep
    ("thesis",),  # the reproductions
    ("tools",),  # calibration, identification, stability maps, sweeps
    ("cli",),
)

#: Today's arrows against the layers: (from, to, the module that imports). Remove each as it is cut.
KNOWN = {
    ("config", "thesis", "knee_ctl/config/feasibility.py"),
    ("config", "strategies", "knee_ctl/config/feasibility.py"),
    ("config", "tools", "knee_ctl/config/feasibility.py"),
}


#: The package's own modules beside the rooms, below every room: they import no room of
#: knee_ctl (``__main__`` is the entry point, the CLI's alias, above them all).
LEAVES = ("log", "extras")


def _rank() -> dict[str, int]:
    return {room: i for i, layer in enumerate(LAYERS) for room in layer}


def arrows() -> set[tuple[str, str, str]]:
    """Every import of one room by another that does not point down: (from, to, module)."""
    rank = _rank()
    found = set()
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = f.relative_to(PACKAGE).parts
        if len(parts) < 2:
            continue  # the package's own __init__ and the stub sit above every room
        room = parts[0]
        for node in ast.walk(ast.parse(f.read_text())):
            names: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # `from knee_ctl import strategies` imports the room strategies
                names = [f"{node.module}.{a.name}" for a in node.names] if node.module == "knee_ctl" else [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                bits = name.split(".")
                if bits[0] != "knee_ctl" or len(bits) < 2 or bits[1] in (room, "_native", "__version__") or bits[1] in LEAVES:
                    continue
                if rank[bits[1]] >= rank[room]:
                    found.add((room, bits[1], f"knee_ctl/{'/'.join(parts)}"))
    return found


def _module_name(f: Path) -> str:
    parts = f.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_imports() -> dict[str, set[str]]:
    """Each module of `knee_ctl` → the modules of `knee_ctl` it imports (inside functions too;
    ``from pkg import name`` counts as the module ``pkg.name`` when there is one, else ``pkg``)."""
    files = {_module_name(f): f for f in sorted(PACKAGE.rglob("*.py"))}
    graph: dict[str, set[str]] = {m: set() for m in files}
    for m, f in files.items():
        package = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    bits = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*bits, base] if base else bits)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                while t and t not in files:
                    t = t.rpartition(".")[0]
                if t and t != m:
                    graph[m].add(t)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while (w := stack.pop()) != v:
                part.append(w)
            if part:
                found.append(sorted([*part, v]))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_modules_import_each_other_in_a_circle():
    assert not circles(module_imports()), "modules that import each other, directly or round a loop (move the shared part into a leaf module both import)"


def test_the_circle_finder_finds_a_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(graph) == [["a", "b", "c"]]
    assert module_imports()["knee_ctl.control.build"] >= {"knee_ctl.control.interpreter", "knee_ctl.config.scenario"}


def test_the_package_leaves_import_no_room():
    for name in LEAVES:
        tree = ast.parse((PACKAGE / f"{name}.py").read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert not {m for m in imported if m.startswith("knee_ctl.")}, f"knee_ctl/{name}.py imports a room: {sorted(imported)}"


def test_every_room_has_a_layer():
    rooms = {p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith("__")}
    assert rooms == set(_rank()), f"rooms without a layer: {sorted(rooms - set(_rank()))}; layers without a room: {sorted(set(_rank()) - rooms)}"


def test_no_room_imports_a_room_above_it_but_the_known_ones():
    now = arrows()
    assert not now - KNOWN, f"new imports up or sideways (move the shared part below, or into the importer): {sorted(now - KNOWN)}"
    assert not KNOWN - now, f"cut, well done: take them off KNOWN: {sorted(KNOWN - now)}"


#: The target crate's modules, bottom to top (docs/architecture.md): the layout of the DPM's
#: samples, the tick (no transport), the one tick driver with its lockstep clock, a run's
#: files, the iceoryx2 services and the roles' ports over them (the `dpm` feature), and what
#: runs over those: the real-time clock, the benchmarks and
#: the host's ends.
RUST_LAYERS: tuple[tuple[str, ...], ...] = (
    ("wire::layout",),
    ("tick",),
    ("drive::timing",),
    ("drive::driver",),
    ("drive::lockstep", "wire::run_files"),
    ("wire::services",),
    ("wire::ports",),
    ("drive::realtime", "wire::host"),
    ("drive::bench",),
)
RUST_SRC = PACKAGE.parent / "rust" / "dsp" / "src"


def _rust_room(path: str) -> str | None:
    for layer in RUST_LAYERS:
        for room in layer:
            if path == room or path.startswith(room + "::"):
                return room
    return None


def rust_arrows() -> set[tuple[str, str, str]]:
    """Every `crate::…` path in knee-dsp that names a module of its own layer's peers or above."""
    import re

    rank = {room: i for i, layer in enumerate(RUST_LAYERS) for room in layer}
    found = set()
    for f in sorted(RUST_SRC.rglob("*.rs")):
        rel = f.relative_to(RUST_SRC).with_suffix("").as_posix().removesuffix("/mod").replace("/", "::")
        room = _rust_room(rel)
        if room is None:
            continue  # lib.rs and wire/mod.rs only gather the modules
        text = "\n".join(line.split("//")[0] for line in f.read_text().splitlines())  # code, not comments
        for m in re.finditer(r"crate::((?:[a-z_]+::)*[a-z_]+)", text):
            to = _rust_room(m.group(1))
            if to is not None and to != room and rank[to] >= rank[room]:
                found.add((room, to, f.relative_to(PACKAGE.parent).as_posix()))
        for m in re.finditer(r"use crate::\{([^}]*)\}", text):
            raise AssertionError(f"{f}: a grouped `use crate::{{{m.group(1)}}}`; write one path per module so this test can read it")
    return found


def test_the_target_crate_has_no_upward_arrows():
    assert not rust_arrows(), f"knee-dsp modules that name a module above them (the tick must not know its transport): {sorted(rust_arrows())}"
