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


def test_this_python_has_the_dev_extras_and_test_sh_checks_them() -> None:
    # the tests run through scripts/test.sh, which installs the dev extras when one is missing
    assert missing_extras.missing("dev") == []
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "missing_extras.py"), "no-such-extra"], capture_output=True)
    assert run.returncode == 0  # an unknown extra asks for the base dependencies only
    assert "scripts/missing_extras.py dev" in (ROOT / "scripts" / "test.sh").read_text()
