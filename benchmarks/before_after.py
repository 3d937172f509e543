"""The same benchmarks on a baseline commit and on this tree, interleaved in one run.

    python -m benchmarks.before_after --base-tree /work/base --base-commit d4f3c74 \
        --only bench_cycle --only bench_identify ... --out benchmarks/results/issue17_before_after

The baseline is a checkout of the baseline commit (``git worktree add DIR COMMIT``); each
benchmark runs there (its own code, with this environment's interpreter) and then here,
one after the other, so both see the same machine state; ratios are new / base for every
numeric leaf the two results share (timings in seconds, throughputs, counts). Rerun with
``--repeat 2`` for a second interleaved pair (base, new, new, base).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _leaves(obj, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = float(obj)
    return out


def _run(tree: Path, name: str, quick: bool) -> dict:
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, PYTHONPATH=str(tree))
        cmd = [sys.executable, "-m", "benchmarks.run", "--only", name, "--out", out] + (["--quick"] if quick else [])
        subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
        return json.loads((Path(out) / f"{name}.json").read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base-tree", required=True, type=Path)
    ap.add_argument("--base-commit", required=True)
    ap.add_argument("--only", action="append", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args(argv)
    new_commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                                text=True).stdout.strip()
    runs = {}
    for name in a.only:
        pairs = []
        for i in range(a.repeat):
            order = (("base", a.base_tree), ("new", HERE)) if i % 2 == 0 else (("new", HERE), ("base", a.base_tree))
            pairs.append({who: _leaves(_run(tree, name, a.quick)) for who, tree in order})
        ratios = {}
        for k in sorted(set(pairs[0]["base"]) & set(pairs[0]["new"])):
            base = [p["base"][k] for p in pairs]
            new = [p["new"][k] for p in pairs]
            ratios[k] = {"base": base, "new": new,
                         "ratio": [n / b if b else None for n, b in zip(new, base)]}
        runs[name] = ratios
        print(name, "done", flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    doc = {"what": "the same benchmarks on the baseline tree and on this tree, interleaved "
                   "(python -m benchmarks.before_after); ratio = new / base per repeat",
           "base_commit": a.base_commit, "new_commit": new_commit, "quick": a.quick, "runs": runs}
    (a.out / "timings.json").write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
