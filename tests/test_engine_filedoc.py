"""docs/engine-file.md is the code's own account of the engine file (issue 18): regenerated
here and compared, so a key added, renamed or given another default shows up as a failing test."""
from __future__ import annotations

import pathlib
import tomllib

from monitor.engine import config as C
from monitor.engine.filedoc import engine_file_markdown

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_page_is_up_to_date():
    page = (ROOT / "docs" / "engine-file.md").read_text(encoding="utf-8")
    assert page == engine_file_markdown(), "regenerate: python -m monitor.engine.filedoc > docs/engine-file.md"


def test_every_key_of_the_reference_file_is_on_the_page():
    page = engine_file_markdown()
    raw = tomllib.loads((ROOT / "monitor" / "engine" / "data" / "m202.toml").read_text(encoding="utf-8"))
    for table, keys in raw.items():
        assert f"## `[{table}]`" in page
        for key in keys:
            assert f"| `{key}` |" in page, f"{table}.{key}"
    for name in C._TABLES:
        assert f"## `[{name}]`" in page
