"""Settings and fixtures shared by the test files.

- Hypothesis: the ``palpate`` profile (no deadline: a first example may compile a loop;
  ``too_slow`` not a failure; 30 examples unless a test says ``@settings(max_examples=n)``).
  ``HYPOTHESIS_PROFILE=<name>`` picks another registered profile.
- Fixtures: ``padded`` (``padded(dt, group)``: a new diagram padded to a test group's block kinds,
  tests/padding.py), ``play`` (tests/padding.play: Playbacks into a block in a padded diagram),
  ``rng`` (a numpy Generator seeded 0).

Blocks are tested one at a time with :func:`palpate.blocks.testing.run_block` (no compile), and in
a compiled diagram with the helpers of tests/padding.py, which share one loop per group.
"""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from tests import padding

settings.register_profile("palpate", max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "palpate"))


@pytest.fixture
def padded():
    """``padded(dt, group)``: a new Diagram padded to ``group`` ("sources", "linear", "plants")."""
    return padding.diagram


@pytest.fixture
def play():
    """``play(block, datasets, group, dt, steps=None)`` -> (sim, res); see tests/padding.play."""
    return padding.play


@pytest.fixture
def rng():
    return np.random.default_rng(0)
