"""Test-wide settings: caches and configs in a temporary folder, no analytics, headless plots."""
import os
import tempfile

_tmp = os.environ.get("CRANK_MONITOR_TEST_TMP") or tempfile.mkdtemp(prefix="crank-monitor-tests-")
for var, sub in (("NUMBA_CACHE_DIR", "numba"), ("MPLCONFIGDIR", "mpl"), ("XDG_CONFIG_HOME", "config"),
                 ("XDG_DATA_HOME", "data"), ("XDG_CACHE_HOME", "cache")):
    os.environ.setdefault(var, os.path.join(_tmp, sub))
os.environ.setdefault("RERUN_TELEMETRY", "false")
os.environ.setdefault("MPLBACKEND", "Agg")

import pathlib  # noqa: E402

import pytest  # noqa: E402

SHARED = pathlib.Path(__file__).resolve().parents[1].parent / "shared"
TUE_DATA = SHARED / "data" / "tue-genset"


@pytest.fixture(scope="session")
def engine():
    from monitor.engine.config import load_engine

    return load_engine()


@pytest.fixture(scope="module")
def cfg(request):
    """The engine a test module works on: the file its module-level ``ENGINE`` names, else the
    reference engine (one fixture for every module; ``engine`` above is the session's M202)."""
    from monitor.engine.config import load_engine

    path = getattr(request.module, "ENGINE", None)
    return load_engine(path) if path is not None else load_engine()
