"""The engine file's reference (``docs/engine-file.md``), written from the code that reads it.

``python -m monitor.engine.filedoc > docs/engine-file.md``; ``tests/test_engine_filedoc.py``
fails when the page and the code differ. Every key of every table: its type, the default the
loader uses when the file omits it, the value in the shipped reference engine file, its
plausibility bound where one exists, and the comment the code gives it.
"""
from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import tokenize

from . import config as C

_HEADER = """# The engine file (TOML): every key

Generated from `monitor/engine/config.py` by `python -m monitor.engine.filedoc` (a test keeps
this page and the code in step). An engine file has one table per part; keys carry their
unit in the name (`_mm`, `_deg`, `_kg`, `_kgm2`, `_pa`, `_k`, `_hz`; angles in degrees of the
cylinder's own cycle, 0 = its firing TDC, unless the key says otherwise). The `[engine]` table
must be present (an empty or mistyped file is refused rather than read as the reference engine);
omitted keys take the default below; `[friction]` and `[model]` are optional as a whole. A bad value is refused with
its key path and the reason (`monitor.engine.config.EngineConfigError`, exit 2 on the command
line). `--engine FILE` on the commands that simulate or write recordings; a recording carries
its engine (`/engine/config`). The shipped reference engine: `monitor/engine/data/m202.toml`
(a DMB M202PB13, four cylinders); a single-cylinder genset: `genset_gx200.toml`.
"""


def _comments(src: str) -> dict[int, str]:
    """Line number -> the comment text on that line."""
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            out[tok.start[0]] = tok.string.lstrip("#").strip()
    return out


def _field_notes() -> dict[str, dict[str, str]]:
    """Per table class, per field: the comment lines right above it and the comment at its
    end, joined (config.py's source parsed once)."""
    src = inspect.getsource(C)
    lines = src.splitlines()
    comments = _comments(src)
    out: dict[str, dict[str, str]] = {}
    for node in ast.parse(src).body:
        if not isinstance(node, ast.ClassDef):
            continue
        notes = out.setdefault(node.name, {})
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                above: list[str] = []
                ln = stmt.lineno - 1
                while ln >= 1 and lines[ln - 1].strip().startswith("#"):
                    above.insert(0, comments.get(ln, ""))
                    ln -= 1
                end = stmt.end_lineno or stmt.lineno
                inline = [comments[ln] for ln in range(stmt.lineno, end + 1) if ln in comments]
                notes[stmt.target.id] = " ".join(t for t in above + inline if t)
    return out


def _fmt(v) -> str:
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, (tuple, list)):
        return "`[" + ", ".join(_fmt(x).strip("`") for x in v) + "]`"
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    return f"`{v!r}`" if v is not None else "(none)"


def engine_file_markdown() -> str:
    """The reference page as Markdown.

    Returns
    -------
    str
        The page: one table per engine-file table, one row per key.
    """
    ref = C.load_engine()
    all_notes = _field_notes()
    out = [_HEADER]
    for tname, cls in C._TABLES.items():
        doc = inspect.getdoc(cls) or ""
        out.append(f"\n## `[{tname}]`\n\n{doc}\n")
        out.append("| key | type | default | reference engine | bound | note |\n|---|---|---|---|---|---|")
        notes = all_notes.get(cls.__name__, {})
        table_ref = getattr(ref, tname)
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                default = _fmt(f.default)
            elif f.default_factory is not dataclasses.MISSING:
                default = _fmt(f.default_factory())
            else:
                default = "required"
            b = C.SIZING_BOUNDS.get(f"{tname}.{f.name}")
            bound = f"{b[0]:g}..{b[1]:g}" if b else ""
            ftype = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
            note = notes.get(f.name, "").replace("|", "\\|")
            out.append(f"| `{f.name}` | `{ftype}` | {default} | {_fmt(getattr(table_ref, f.name))} | {bound} | "
                       f"{note} |")
    return "\n".join(out) + "\n"


def main() -> int:
    """Print the page (``python -m monitor.engine.filedoc > docs/engine-file.md``).

    Returns
    -------
    int
        The exit status, 0.
    """
    print(engine_file_markdown(), end="")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

