import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).parent))

import harness  # noqa: E402
import pytest  # noqa: E402


def pytest_configure(config):
    if not harness.FMU.exists():
        raise pytest.UsageError(f"{harness.FMU} not found: run `cargo xtask fmu` first")
