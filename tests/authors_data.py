"""Where the tests read the authors' files (the conftest's ``BASU2025``; this folder is on sys.path)."""

from __future__ import annotations

import os
from pathlib import Path


def _fetched() -> Path:
    import platformdirs

    home = os.environ.get("CAUSALPLAN_DATA_DIR") or platformdirs.user_data_dir("causalplan", appauthor=False)
    return Path(home) / "basu2025"


def authors_data(shared: Path) -> Path:
    """``shared/basu2025`` beside the checkout, else $CAUSALPLAN_BASU2025_DIR, else what `causalplan data get basu2025`
    fetched into the user's data folder (read, never written); the readers are pointed at the one chosen."""
    beside = shared / "basu2025"
    if (beside / "README.md").is_file():
        return beside
    chosen = Path(os.environ.get("CAUSALPLAN_BASU2025_DIR") or _fetched())
    if not (chosen / "README.md").is_file():
        return beside
    os.environ["CAUSALPLAN_BASU2025_DIR"] = str(chosen)
    return chosen
