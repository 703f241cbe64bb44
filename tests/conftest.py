"""Shared fixtures.  The open hand is read once per test session from its shipped asset.

bpy (Blender as a Python module) is a declared test dependency (``pip install -e
'.[test]'``): without it the run stops here with one error instead of skipping every
Blender test and passing.
"""

import sys

import pytest
import torch


def pytest_configure(config):
    """Fail the whole run, before collection, when bpy cannot be imported."""
    try:
        import bpy  # noqa: F401
    except Exception as exc:  # ImportError, or OSError for a missing shared library
        raise pytest.UsageError(
            f"bpy (Blender as a Python module) is a test dependency but `import bpy` fails in "
            f"{sys.executable}: {exc}. Run `make setup` (installs bpy and the Debian libraries it loads); "
            "the Blender tests are not skipped.") from None


@pytest.fixture(scope="session")
def hand64():
    """The open hand in float64, for tight numerical comparisons."""
    from ddfho.hand import open_hand

    return open_hand(torch.float64)


@pytest.fixture(scope="session")
def hand32():
    from ddfho.hand import open_hand

    return open_hand(torch.float32)
