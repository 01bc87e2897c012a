"""Scores of evaluation episodes as the paper's tables report them."""

from __future__ import annotations

from ._ipl import d4rl_score

__all__ = ["d4rl_score"]
