"""Numpydoc on the physics layer (issue 17): every public top-level function of
monitor/engine/*.py and monitor/dynamics/*.py has a docstring with a Parameters and a
Returns section; in the physics modules also a References section (the source of the
formula, or "derived here" / "no formula" said in words). Static: the files are parsed,
not imported (no numba compilation)."""
from __future__ import annotations

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("monitor/engine", "monitor/dynamics")

#: Modules whose public functions need a References section.
PHYSICS_MODULES = {
    "monitor/engine/geometry.py", "monitor/engine/thermo.py", "monitor/engine/equilibrium.py",
    "monitor/engine/properties.py", "monitor/engine/heat_transfer.py", "monitor/engine/combustion.py",
    "monitor/engine/flows.py", "monitor/engine/cylinder.py",
    "monitor/dynamics/crank.py", "monitor/dynamics/friction.py", "monitor/dynamics/torque.py",
    "monitor/dynamics/inertia.py",
}
#: Modules that need Parameters/Returns but no References (no physics formula in them).
PLAIN_MODULES = {
    "monitor/engine/__init__.py", "monitor/engine/config.py", "monitor/engine/filedoc.py",
    "monitor/dynamics/__init__.py", "monitor/dynamics/plot.py",
}

#: Functions without a Parameters section, each with the reason (checked: they take no arguments).
NO_PARAMETERS = {
    "monitor/engine/config.py::default_engine": "takes no arguments (the shipped reference engine)",
    "monitor/engine/thermo.py::load_nasa9": "takes no arguments (the shipped NASA-9 data)",
    "monitor/engine/thermo.py::air_molar_mass_kg_mol": "takes no arguments (standard dry air)",
    "monitor/engine/equilibrium.py::burned_species_set": "takes no arguments (the fixed product species)",
    "monitor/engine/filedoc.py::engine_file_markdown": "takes no arguments (the page of the code's tables)",
    "monitor/engine/filedoc.py::main": "takes no arguments (prints the page)",
}
#: Functions without a Returns section, each with the reason (checked: they return no value).
NO_RETURNS: dict[str, str] = {}

def _modules() -> list[pathlib.Path]:
    files: list[pathlib.Path] = []
    for pkg in PACKAGES:
        files.extend(sorted((ROOT / pkg).glob("*.py")))
    return files


def _rel(path: pathlib.Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _public_functions(path: pathlib.Path) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    tree = ast.parse(path.read_text("utf-8"), filename=str(path))
    return [n for n in tree.body
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and not n.name.startswith("_")]


def _public_methods(path: pathlib.Path) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    tree = ast.parse(path.read_text("utf-8"), filename=str(path))
    out = []
    for cls in tree.body:
        if isinstance(cls, ast.ClassDef) and not cls.name.startswith("_"):
            out += [(f"{cls.name}.{m.name}", m) for m in cls.body
                    if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and not m.name.startswith("_")]
    return out


def _is_heading(lines: list[str], i: int) -> bool:
    """Line i is a numpydoc section heading: a title underlined by as many dashes."""
    if i + 1 >= len(lines):
        return False
    title, under = lines[i].strip(), lines[i + 1].strip()
    return bool(title) and re.fullmatch(r"-+", under) is not None and len(under) == len(title)


def section(doc: str, name: str) -> str | None:
    """Body of the numpydoc section ``name`` (up to the next heading), None if absent."""
    lines = doc.splitlines()
    for i in range(len(lines)):
        if lines[i].strip() == name and _is_heading(lines, i):
            body = []
            for j in range(i + 2, len(lines)):
                if _is_heading(lines, j):
                    break
                body.append(lines[j])
            return "\n".join(body)
    return None


def _has_arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    a = fn.args
    return bool(a.posonlyargs or a.args or a.kwonlyargs or a.vararg or a.kwarg)


def _returns_value(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    stack = list(fn.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue  # a nested scope's return is not ours
        if isinstance(node, ast.Return) and node.value is not None:
            return True
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        stack.extend(ast.iter_child_nodes(node))
    return False


def problems(path: pathlib.Path) -> list[str]:
    """Every missing docstring or section of the public top-level functions of one file."""
    rel = _rel(path)
    out = []
    for fn in _public_functions(path):
        key = f"{rel}::{fn.name}"
        doc = ast.get_docstring(fn)
        if not doc:
            out.append(f"{key}: no docstring")
            continue
        if not doc.splitlines()[0].strip():
            out.append(f"{key}: the docstring does not start with a one-line summary")
        needed = []
        if key not in NO_PARAMETERS:
            needed.append("Parameters")
        if key not in NO_RETURNS:
            needed.append("Returns")
        if rel in PHYSICS_MODULES:
            needed.append("References")
        for name in needed:
            body = section(doc, name)
            if body is None:
                out.append(f"{key}: no {name} section")
            elif not body.strip():
                out.append(f"{key}: empty {name} section")
    return out


def test_every_module_is_classified():
    rels = {_rel(p) for p in _modules()}
    assert rels, "no modules found"
    unclassified = rels - PHYSICS_MODULES - PLAIN_MODULES
    assert not unclassified, f"add these modules to PHYSICS_MODULES or PLAIN_MODULES: {sorted(unclassified)}"
    gone = (PHYSICS_MODULES | PLAIN_MODULES) - rels
    assert not gone, f"listed modules that no longer exist: {sorted(gone)}"


@pytest.mark.parametrize("path", _modules(), ids=_rel)
def test_public_functions_have_numpydoc_sections(path):
    assert problems(path) == []


def test_exemptions_are_real_and_few():
    found = {f"{_rel(p)}::{fn.name}": fn for p in _modules() for fn in _public_functions(p)}
    for key, reason in NO_PARAMETERS.items():
        assert reason, key
        assert key in found, f"{key} is exempt from Parameters but does not exist"
        assert not _has_arguments(found[key]), f"{key} is exempt from Parameters but takes arguments"
    for key, reason in NO_RETURNS.items():
        assert reason, key
        assert key in found, f"{key} is exempt from Returns but does not exist"
        assert not _returns_value(found[key]), f"{key} is exempt from Returns but returns a value"
    assert len(NO_PARAMETERS) + len(NO_RETURNS) <= 10


def test_public_methods_have_a_docstring():
    missing = [f"{_rel(p)}::{q}" for p in _modules() for q, m in _public_methods(p) if not ast.get_docstring(m)]
    assert missing == []


def test_docstrings_do_not_point_outside_the_repository():
    """No docstring names the shared folder or its reference sheet (a user has neither)."""
    bad = []
    for p in _modules():
        tree = ast.parse(p.read_text("utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node) or ""
                if any(s in doc for s in ("/work/shared", "../shared", "PHYSICS_REFERENCES")):
                    bad.append(f"{_rel(p)}::{getattr(node, 'name', '<module>')}")
    assert bad == []


def test_the_section_check_sees_a_missing_section():
    doc = "Summary.\n\nParameters\n----------\nx : float\n    In metres.\n\nReferences\n----------\n.. [1] A.\n"
    assert section(doc, "Parameters").strip().startswith("x : float")
    assert section(doc, "References").strip() == ".. [1] A."
    assert section(doc, "Returns") is None
    assert section("Summary.\n\nReturns\n-------\n\nNotes\n-----\nText.\n", "Returns").strip() == ""
    assert section("Summary mentioning Returns and References in prose.\n", "Returns") is None
