import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).parent))

import harness  # noqa: E402
import pytest  # noqa: E402


def pytest_configure(config):
    for m in harness.MODELS.values():
        if not m.fmu.exists():
            raise pytest.UsageError(f"{m.fmu} not found: run `cargo xtask fmu` first")


@pytest.fixture(params=list(harness.MODELS), ids=str)
def model(request):
    """Each FMU of the crate in turn: the contract tests hold for both."""
    return harness.MODELS[request.param]
