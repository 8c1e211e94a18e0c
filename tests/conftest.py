from pathlib import Path

import pytest


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data`` relative to the repository root; the test is skipped without it."""
    path = Path(__file__).resolve().parents[1].parent / "shared" / "data"
    if not path.is_dir():
        pytest.skip(f"shared data not found at {path}")
    return path
