"""The built wheel holds every data file the packages read at run time, and they load from an install.

The wheel is built from a copy of the git-tracked files (what a clone has) without network or build
isolation; the data files it must hold are derived from the source tree — every tracked non-Python
file under a package — so a new data file that pyproject's package-data misses fails here. The wheel
is then installed into a temporary target (``pip install --no-deps --target``) and every shipped
checkpoint and table is loaded from there, in a subprocess with the target first on ``sys.path``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("graspenvs", "grasp_models", "policies", "eval")
BUILD_FILES = ("pyproject.toml", "README.md")  # what setuptools reads besides the packages


def tracked_files() -> list[str]:
    """Repository-relative paths of the tracked files under the packages (git), or of every file there
    outside caches when this is not a git checkout."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--", *PACKAGES], capture_output=True,
                             check=True, timeout=60).stdout.decode()
        files = [f for f in out.split("\0") if f]
    except (OSError, subprocess.CalledProcessError):
        files = [str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts]
    return sorted(f for f in files if (ROOT / f).is_file())  # a file deleted but not yet committed is no data


def data_files() -> list[str]:
    """The non-Python files of the packages: what pyproject's package-data must put in the wheel."""
    return [f for f in tracked_files() if not f.endswith(".py")]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for f in [*BUILD_FILES, *tracked_files()]:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    dist = tmp_path_factory.mktemp("dist")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "--quiet", "-w", str(dist), str(src)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    (whl,) = dist.glob("graspenvs-*.whl")
    return whl


def test_every_data_file_of_the_packages_is_in_the_wheel(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = data_files()
    assert {"graspenvs/objects/catalogue.json", "grasp_models/checkpoints/shape_classifier_v2.json",
            "grasp_models/diffusion/config.json", "policies/checkpoints/alignment_v1.pt"} <= set(expected)
    assert {f"{pkg}/py.typed" for pkg in PACKAGES} <= set(expected)
    missing = [f for f in expected if f not in names]
    assert not missing, f"not in the wheel (add them to [tool.setuptools.package-data]): {missing}"
    modules = [f for f in tracked_files() if f.endswith(".py")]
    assert [f for f in modules if f not in names] == []


# Run in the installed copy: every shipped file through the loader the code uses for it, and the
# default paths (derived from each module's __file__) resolved inside the install.
LOAD_EVERYTHING = r"""
import json, sys
from pathlib import Path

target = Path(sys.argv[1]).resolve()
expected = json.loads(sys.argv[2])

import graspenvs
assert Path(graspenvs.__file__).resolve().is_relative_to(target), graspenvs.__file__

from graspenvs.cases import CASES_DIR, load_cases
from graspenvs.objects import load_catalogue
from graspenvs.objects.library import CATALOGUE_FILE, YCB_ATTRIBUTES_FILE, load_ycb_attributes
from grasp_models.diffusion.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from grasp_models.diffusion.train import CONFIG_PATH, load_config
from grasp_models.evaluator.checkpoint import load_evaluator
from grasp_models.language.shape_classifier import CHECKPOINT as SHAPE_CLASSIFIER, ShapeClassifier, shipped_classifier
from grasp_models.liegrasp.checkpoint import load_liegrasp
from grasp_models.registry import PROPOSER_NAMES, make_proposer
from policies.alignment.checkpoint import DEFAULT_CHECKPOINT as ALIGNMENT, PLACE_CHECKPOINT as ALIGNMENT_PLACE, load_checkpoint as load_alignment
from policies.registry import make_policy

for default in (CASES_DIR, CATALOGUE_FILE, YCB_ATTRIBUTES_FILE, DEFAULT_CHECKPOINT, CONFIG_PATH, SHAPE_CLASSIFIER, ALIGNMENT,
                ALIGNMENT_PLACE):
    assert Path(default).resolve().is_relative_to(target), default


def load(rel):
    path = target / rel
    name = path.name
    if name == "py.typed":
        return path.is_file()
    if name.endswith(".log.jsonl"):  # training logs: provenance, one JSON object per line
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if path.parent == CASES_DIR:
        task, split = path.stem.rsplit("_", 1)
        return load_cases(task, split)
    if path == CATALOGUE_FILE:
        return load_catalogue("procedural")
    if path == YCB_ATTRIBUTES_FILE:  # the YCB models' attributes (their meshes are the user's)
        return load_ycb_attributes(path)
    if path == CONFIG_PATH:
        return load_config()
    if path == SHAPE_CLASSIFIER:
        return ShapeClassifier.load(path)
    if name.startswith("diffusion"):
        return load_checkpoint(path)
    if name.startswith("evaluator"):
        return load_evaluator(path)
    if name.startswith("liegrasp"):
        return load_liegrasp(path)
    if path in (ALIGNMENT, ALIGNMENT_PLACE):
        return load_alignment(path)
    raise SystemExit(f"no loader for the shipped file {rel}: add one to tests/test_wheel.py")


for rel in expected:
    assert load(rel), rel
assert shipped_classifier().categories
for name in PROPOSER_NAMES:  # every built-in proposer finds its default checkpoints
    make_proposer(name)
make_policy("a2", seed=0)
print("loaded", len(expected))
"""


def test_installed_wheel_loads_every_shipped_checkpoint_and_table(wheel, tmp_path):
    target = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet",
                           "--target", str(target), str(wheel)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    expected = data_files()
    env = {**os.environ, "PYTHONPATH": str(target)}  # the install first: the checkout is not on the path
    run = subprocess.run([sys.executable, "-c", LOAD_EVERYTHING, str(target), json.dumps(expected)],
                         capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.split()[-2:] == ["loaded", str(len(expected))]
