"""Errors of the perception stage: each message is one line that says what is wrong, where, and what to do."""

from __future__ import annotations

from ..errors import OneShotError


class PerceptionError(OneShotError, RuntimeError):
    """Perception cannot run on this input (a dataset without depth, a camera without extrinsics, markers that
    never appear, ...)."""


class ObjectDatabaseError(OneShotError, ValueError):
    """An object database that does not parse or does not validate; the message names the file and the key."""
