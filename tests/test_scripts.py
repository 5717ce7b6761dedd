"""scripts/missing_extras.py: what scripts/test.sh checks before running the tests."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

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
