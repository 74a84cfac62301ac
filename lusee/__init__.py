"""The application layer of the LuSEE-Night shadow and power toolkit.

The one package that sees everything: the command line (:mod:`lusee.cli`), the
scenario schema and loader (:mod:`lusee.scenario`), the model chain
(:mod:`lusee.chain`), the study orchestrator with its stage cache
(:mod:`lusee.study`), and the trades with their executors (:mod:`lusee.trades`,
:mod:`lusee.executors`). Imports run one way: ``meshes <- lusee_geom <- sim <-
viz <- lusee``.
"""

from __future__ import annotations

from lusee_geom import __version__

__all__ = ["__version__"]
