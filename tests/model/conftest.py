"""Fixtures for tests/model."""

import pytest
import torch

from model_helpers import make_batch


@pytest.fixture
def batch():
    return make_batch()


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)

