"""scripts/missing_extras.py: what scripts/test.sh checks before running the tests."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("missing_extras", ROOT / "scripts" / "missing_extras.py")
assert spec is not None and spec.loader is not None
missing_extras = importlib.util.module_from_spec(spec)
spec.loader.exec_module(missing_extras)

PROJECT = {
    "name": "causalplan",
    "dependencies": ["numpy>=1.26", "Typer>=0.12"],
    "optional-dependencies": {
        "embedded": ["llama-cpp-python>=0.3.16"],
        "server": ["llama_cpp_python[server]>=0.3.16"],
        "pomcp": ["numba>=0.60"],
        "all": ["causalplan[embedded,server]"],
        "dev": ["causalplan[all]", "pytest>=8.0", "types-PyYAML>=6.0; python_version >= '3.11'"],
    },
}


def test_requirements_follow_self_references_and_keep_other_packages_extras() -> None:
    assert missing_extras.requirements("dev", PROJECT) == {
        "causalplan": set(),
        "numpy": set(),
        "typer": set(),
        "llama-cpp-python": {"server"},
        "pytest": set(),
        "types-pyyaml": set(),
    }
    assert set(missing_extras.requirements("pomcp", PROJECT)) == {"causalplan", "numpy", "typer", "numba"}


def test_missing_names_what_is_not_installed() -> None:
    project = {
        "name": "pytest",  # installed: the project itself is checked too
        "dependencies": ["hypothesis"],
        "optional-dependencies": {"dev": ["pytest[nosuchextra]", "no-such-distribution-h6>=1", "numpy"]},
    }
    assert missing_extras.missing("dev", project) == ["no-such-distribution-h6"]
    assert missing_extras.missing("other", project) == []
    assert "no-such-project-h6" in missing_extras.missing("dev", {**project, "name": "no-such-project-h6"})


def test_test_sh_installs_the_dev_extras_when_one_is_missing() -> None:
    script = (ROOT / "scripts" / "test.sh").read_text()
    assert "scripts/missing_extras.py dev" in script and "bash scripts/setup.sh dev" in script
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "missing_extras.py"), "no-such-extra"],
                         capture_output=True, text=True)
    assert run.returncode in (0, 1) and (run.returncode == 0) == (run.stdout == "")


@pytest.mark.slow
def test_cluster_demo_plays_the_recipe_on_one_machine() -> None:
    """scripts/cluster_demo.sh: PostgreSQL on a unix socket, Ray on loopback, two drivers, one killed mid-run."""
    pytest.importorskip("psycopg", reason="the demo needs the postgres extra (pip install 'causalplan[postgres]')")
    pytest.importorskip("ray", reason="the demo needs ray (pip install 'causalplan[ray]')")
    if shutil.which("initdb") is None and not list(Path("/usr/lib/postgresql").glob("*/bin/initdb")):
        pytest.skip("PostgreSQL's initdb is not installed (Debian: apt-get install postgresql)")
    env = {**os.environ, "PYTHON": sys.executable,
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "cluster_demo.sh")], capture_output=True, text=True,
                          timeout=120, env=env)
    if proc.returncode == 2 and "private network namespace" in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = proc.stdout
    killed = re.search(r"driver A \(--executor ray\) killed with SIGKILL at (\d+) stored episodes", out)
    assert killed and int(killed.group(1)) > 0, out
    total = re.search(r"demo: (\d+) of (\d+) episodes stored, 0 duplicates, 0 leases left", out)
    assert total and total.group(1) == total.group(2), out
    assert re.search(r"driver B \(plain experiment run\): .*: [1-9]\d* episodes played", out), out  # it finished the grid
    assert re.search(r"rerun of driver A: .*: 0 episodes played", out), out
    assert "Traceback" not in proc.stderr
