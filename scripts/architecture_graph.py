"""The import graph of the code, drawn from the code: folders, their imports, circles and breaches.

Reads the imports of every module of ``tabletennis`` and ``reps`` (grimp, the graph behind
import-linter), folds them into one node per folder (``tabletennis.physics``, ...), and writes a
Mermaid flowchart of the folders with every import between them into ``docs/architecture.md``
(between the ``import-graph`` markers), with the counts that must stay zero: import circles
between modules and imports from a lower layer to a higher one (the layers of the contract in
``pyproject.toml``).

    python scripts/architecture_graph.py            # rewrite the picture in the docs
    python scripts/architecture_graph.py --check    # exit 1 if the docs' picture is stale
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
START, END = "<!-- import-graph:start -->", "<!-- import-graph:end -->"


def layers() -> list[list[str]]:
    """The folders of the layers contract, top first (siblings of one layer together)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contract = next(c for c in config["tool"]["importlinter"]["contracts"] if c["type"] == "layers")
    return [[p.strip() for p in layer.replace(":", "|").split("|")] for layer in contract["layers"]]


def folder_of(module: str) -> str:
    """The node a module is drawn in: its folder (``tabletennis.X`` or ``reps``/``reps.X``)."""
    parts = module.split(".")
    if parts[0] == "reps":
        return "reps.benchmarks" if parts[1:2] == ["benchmarks"] else "reps"
    return ".".join(parts[:2])


def module_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(root: str) -> None:
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append(
                        (child, iter(sorted(graph.find_modules_directly_imported_by(child))))
                    )
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def folder_edges(graph: grimp.ImportGraph) -> dict[tuple[str, str], int]:
    """Imports between folders: ``(importer, imported) -> number of module imports``."""
    edges: dict[tuple[str, str], int] = {}
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            a, b = folder_of(module), folder_of(imported)
            if a != b:
                edges[(a, b)] = edges.get((a, b), 0) + 1
    return edges


def upward_imports(edges: dict[tuple[str, str], int]) -> list[tuple[str, str]]:
    """Folder imports that run from a lower layer to a higher one (or between independents)."""
    rank = {name: r for r, layer in enumerate(layers()) for name in layer}
    return sorted(
        (a, b) for a, b in edges if a in rank and b in rank and rank[a] >= rank[b] and a != b
    )


def mermaid(edges: dict[tuple[str, str], int]) -> str:
    """The folders as a Mermaid flowchart, top layer first, one arrow per importing pair."""
    order = ["tabletennis", *(name for layer in layers() for name in layer)]
    order += ["reps.benchmarks", "reps"]  # the package root first: it imports reps.threads
    lines = ["```mermaid", "flowchart TD"]
    for name in order:
        lines.append(f'    {name.replace(".", "_")}["{name.removeprefix("tabletennis.")}/"]')
    for a, b in sorted(edges, key=lambda e: (order.index(e[0]), order.index(e[1]))):
        lines.append(f"    {a.replace('.', '_')} --> {b.replace('.', '_')}")
    lines.append("```")
    return "\n".join(lines)


def section() -> str:
    """The generated part of the docs: the picture and the counts under it."""
    graph = grimp.build_graph("tabletennis", "reps", include_external_packages=False)
    edges = folder_edges(graph)
    cycles, upward = module_cycles(graph), upward_imports(edges)
    counts = (
        f"{len(graph.modules)} modules; **{len(cycles)} import circles** between modules; "
        f"**{len(upward)} imports from a lower layer to a higher one**. An arrow: some module "
        "of one folder imports a module of the other."
    )
    details = [f"- circle: {' -> '.join(c)}" for c in cycles]
    details += [f"- upward: {a} -> {b}" for a, b in upward]
    body = [START, mermaid(edges), "", counts, *details, END]
    return "\n".join(body)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the docs are stale")
    args = parser.parse_args(argv)
    text = DOC.read_text()
    if START not in text or END not in text:
        print(f"{DOC}: no {START} ... {END} block", file=sys.stderr)
        return 2
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    new = head + section() + tail
    if args.check:
        if new != text:
            print(f"{DOC.relative_to(ROOT)}: the import graph is stale; run {__file__}")
            return 1
        print("the import graph in the docs is the code's")
        return 0
    DOC.write_text(new)
    print(f"wrote the import graph into {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
