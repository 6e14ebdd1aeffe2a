"""Old code against new, one command: ``cadc bench --quick`` on two git revisions, alternately.

    python benchmarks/compare.py OLD NEW [--rounds 3] [--full] [--venv] [--json FILE]

Each revision is checked out once (``git worktree add --detach``, in a temporary folder) and
benchmarked in a fresh environment: its own numba cache (``NUMBA_CACHE_DIR``, so nothing
compiled by one revision is loaded by the other) and its own sources on ``PYTHONPATH`` in this
environment's interpreter; with ``--venv``, a virtual environment of its own as well, with the
revision installed from its own files (``pip install DIR[bench]``: minutes, and the registry
must be reachable). The first call of each revision only compiles its kernels (untimed); the
timed calls then alternate OLD, NEW, OLD, NEW, ... so that a slow spell of the machine falls
on both alike.

Prints, for every timing both revisions report (medians, in the units of ``cadc bench``), the
median over the rounds of each revision, its spread (lowest to highest round) and NEW / OLD.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(cmd: list[str], **kw: object) -> None:
    subprocess.run(cmd, check=True, **kw)  # type: ignore[call-overload]


def checkout(rev: str, where: Path) -> Path:
    """A detached worktree of ``rev`` at ``where``."""
    _run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--force", str(where), rev],
         stdout=subprocess.DEVNULL)  # fmt: skip
    return where


def environment(tree: Path, work: Path, venv: bool) -> tuple[list[str], dict[str, str]]:
    """The command that runs ``cadc bench`` for ``tree`` and its environment variables."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(work / "numba-cache")}
    env.pop("PYTHONPATH", None)
    if venv:
        _run([sys.executable, "-m", "venv", str(work / "venv")])
        py = str(work / "venv" / "bin" / "python")
        _run([py, "-m", "pip", "install", "-q", f"{tree}[bench]"])
    else:
        py = sys.executable
        env["PYTHONPATH"] = str(tree / "src")
    code = "import sys; from cadc.cli import app; sys.exit(app())"
    return [py, "-c", code, "bench"], env


def leaves(doc: object, prefix: str = "") -> dict[str, float]:
    """The medians (and ratios) of a ``cadc bench --json`` document, flattened."""
    out: dict[str, float] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            if k in ("machine", "notes", "quick", "n"):
                continue
            out.update(leaves(v, f"{prefix}{k}."))
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        name = prefix[:-1]
        if name.endswith(".median") or name.startswith("ratios.") or "realtime" in name:
            out[name] = float(doc)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="the full cadc bench, not --quick")
    ap.add_argument("--venv", action="store_true", help="a virtual environment per revision")
    ap.add_argument("--json", type=Path, help="write every round's results here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="cadc-compare-") as tmp:
        base = Path(tmp)
        runs: dict[str, tuple[list[str], dict[str, str]]] = {}
        trees = []
        try:
            for label, rev in (("old", args.old), ("new", args.new)):
                work = base / label
                work.mkdir()
                tree = checkout(rev, work / "tree")
                trees.append(tree)
                runs[label] = environment(tree, work, args.venv)
            quick = [] if args.full else ["--quick"]
            results: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
            docs: dict[str, list[object]] = {"old": [], "new": []}
            for r in range(args.rounds + 1):  # round 0 compiles the kernels: not counted
                for label in ("old", "new"):
                    cmd, env = runs[label]
                    out = base / label / f"bench-{r}.json"
                    print(f"round {r}: {label} ({getattr(args, label)})", file=sys.stderr)
                    _run([*cmd, *quick, "--json", str(out)], env=env, stdout=subprocess.DEVNULL)
                    if r:
                        doc = json.loads(out.read_text(encoding="utf-8"))
                        docs[label].append(doc)
                        results[label].append(leaves(doc))
        finally:
            for tree in trees:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(tree)], check=False)  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(docs, indent=1) + "\n", encoding="utf-8")
    keys = sorted(set(results["old"][0]) & set(results["new"][0]))
    print(f"{'benchmark':60s} {'old':>18s} {'new':>18s} {'new/old':>8s}")
    for k in keys:
        o = [r[k] for r in results["old"] if k in r]
        n = [r[k] for r in results["new"] if k in r]
        mo, mn = statistics.median(o), statistics.median(n)
        spread = lambda v: f"[{min(v):.3g}, {max(v):.3g}]"  # noqa: E731
        ratio = mn / mo if mo else float("nan")
        print(f"{k:60s} {mo:8.3g} {spread(o):>9s} {mn:8.3g} {spread(n):>9s} {ratio:8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
