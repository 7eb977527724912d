"""The size limits of the code hold: modules, functions and parameter lists stay small.

No module of ``tabletennis/`` or ``reps/`` over 600 lines, no function or method over 80 lines
(from ``def`` to its last line), and none with more than 8 parameters (``self``/``cls`` not
counted, ``*args``/``**kwargs`` one each): options that travel together are one frozen value.
The last test runs the same check on a module made to break each limit, so the first cannot
pass for want of a working checker.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES, MAX_FUNCTION_LINES, MAX_PARAMETERS = 600, 80, 8


def _parameters(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    args = node.args
    named = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    return (
        len([a for a in named if a not in ("self", "cls")]) + bool(args.vararg) + bool(args.kwarg)
    )


def violations(path: Path, name: str) -> list[str]:
    """Every limit that the module at ``path`` breaks, one line each."""
    source = path.read_text()
    found = []
    lines = len(source.splitlines())
    if lines > MAX_MODULE_LINES:
        found.append(f"{name}: {lines} lines (> {MAX_MODULE_LINES})")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f"{name}:{node.lineno} {node.name}: {length} lines")
            count = _parameters(node)
            if count > MAX_PARAMETERS:
                found.append(f"{name}:{node.lineno} {node.name}: {count} parameters")
    return found


def test_modules_functions_and_parameter_lists_stay_within_the_limits():
    found = []
    for package in ("tabletennis", "reps"):
        for path in sorted((ROOT / package).rglob("*.py")):
            found += violations(path, str(path.relative_to(ROOT)))
    assert found == [], "\n".join(found)


def test_the_checker_sees_each_limit_broken(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    params = ", ".join(f"a{i}" for i in range(MAX_PARAMETERS + 1))
    padding = "\n" * MAX_MODULE_LINES
    module = tmp_path / "big.py"
    module.write_text(f"def long():\n{body}\n\n\ndef wide(self, {params}):\n    pass\n{padding}")
    found = violations(module, "big.py")
    assert any("long: 81 lines" in f for f in found), found
    assert any("wide: 9 parameters" in f for f in found), found
    assert any(f.startswith("big.py: ") and "lines" in f for f in found), found
