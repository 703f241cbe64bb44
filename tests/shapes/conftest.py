"""Procedural objects built once per session: 10 seeds per category (about 15 s)."""

import pytest

from ddfho.shapes import CATEGORIES, generate

#: Seeds per category shared by the shape tests.
SEEDS = tuple(range(10))


@pytest.fixture(scope="session")
def procedural_objects():
    """{category: [ObjectMesh for seed in SEEDS]}."""
    return {c: [generate(c, s) for s in SEEDS] for c in CATEGORIES}
