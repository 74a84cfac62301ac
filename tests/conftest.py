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

import contextlib
import io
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


#: The smallest complete study: two days at 2 h steps, no trades and no playback.
TINY_STUDY = """
[time]
start = "2026-01-10T18:00"
stop = "2026-01-12T18:00"
step = "2h"
[report]
trades = false
year = false
playback = false
layout_tops = ["border"]
"""


@pytest.fixture(scope="session")
def tiny_study(tmp_path_factory):
    """One ``lusee run`` of :data:`TINY_STUDY` through the command line, shared by the
    tests that read it or copy it (never change it in place): ``scenario`` (the TOML
    file), ``run`` (the run directory) and ``stderr`` (what the run logged, piped)."""
    from lusee.cli import main

    d = tmp_path_factory.mktemp("tiny-study")
    scenario = d / "tiny.toml"
    scenario.write_text(TINY_STUDY)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["run", "-s", str(scenario), "-o", str(d / "run")])
    assert rc == 0, err.getvalue()
    return {"scenario": scenario, "run": d / "run", "stderr": err.getvalue()}
