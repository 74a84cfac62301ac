"""Test-wide settings: a private result cache, so tests never read a user's cache,
and deterministic property tests.

Hypothesis runs derandomized with no example database by default (the README's
test command and CI), so every run draws the same examples and a run can never
fail on a case the previous one did not see. ``HYPOTHESIS_PROFILE=explore``
draws new examples on every run and keeps the failures it finds in
``.hypothesis/`` for replay, for a developer hunting edge cases::

    HYPOTHESIS_PROFILE=explore python -m pytest -q tests/test_shading.py
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("LUSEE_CACHE_DIR", str(tmp_path_factory.mktemp("lusee-cache")))
    yield
    mp.undo()
