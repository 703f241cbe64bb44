"""Shared fixtures.  The open hand is built once per test session (about 3 s)."""

import os
import tempfile

import pytest
import torch

# Keep the tests hermetic: derived-file caches go to a fresh folder, never the user's.
os.environ["DDFHO_CACHE_DIR"] = tempfile.mkdtemp(prefix="ddfho-test-cache-")


@pytest.fixture(scope="session")
def hand64():
    """The open hand in float64, for tight numerical comparisons."""
    from ddfho.hand import open_hand

    return open_hand(torch.float64)


@pytest.fixture(scope="session")
def hand32():
    from ddfho.hand import open_hand

    return open_hand(torch.float32)
