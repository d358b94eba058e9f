"""Run one bench script against an older revision of the package and against the working tree, in turn.

Wall times differ ~3× between machines of this kind on different days, so before / after figures
are only comparable when measured in one run. The bench script is always the working tree's; only
the packages it imports (``graspenvs``, ``grasp_models``, ``policies``, ``eval``) come from ``--base``
(``git archive`` into a temporary folder put first on ``PYTHONPATH``). The script sees
``GRASPENVS_BENCH_LABEL`` = ``base`` or ``working-tree`` (e.g. to keep the two runs' outputs apart).

Run: ``.venv/bin/python bench/compare_revisions.py --base HEAD~3 bench/bench_grasp_primitive.py --scenes 6``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def checkout(rev: str, into: Path) -> None:
    """The tracked files of ``rev`` under ``into`` (no .git, nothing of the working tree)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)


def run(script: str, args: list[str], package_root: Path | None) -> int:
    env = dict(os.environ, GRASPENVS_BENCH_LABEL="base" if package_root is not None else "working-tree")
    if package_root is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(package_root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run([sys.executable, script, *args], env=env, cwd=ROOT, check=False).returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="git revision to measure first (e.g. a commit before a change)")
    ap.add_argument("script", help="bench script of the working tree, e.g. bench/bench_episode.py")
    ap.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the bench script")
    a = ap.parse_args()
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", a.base], check=True,
                         capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="graspenvs-base-") as tmp:
        checkout(a.base, Path(tmp))
        print(f"===== base {a.base} ({rev}) =====", flush=True)
        rc_base = run(a.script, a.args, Path(tmp))
    print("===== working tree =====", flush=True)
    rc = run(a.script, a.args, None)
    sys.exit(rc_base or rc)


if __name__ == "__main__":
    main()
