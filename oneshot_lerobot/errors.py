"""The one base of every error a user can fix, and the CLI's rule for it.

Every user-facing error of the project derives from `OneShotError`: the CLI prints it as one line
(`oneshot <verb>: error: <message>`) and exits with `EXIT_USAGE`; anything else is a bug and keeps its traceback.
A message says what is wrong, where (file, topic, episode, flag) and what to do. Subclasses also derive from the
builtin they refine (`ValueError`, `FileExistsError`, ...) so library callers can catch either.
"""

from __future__ import annotations

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT: what a shell reports for a Ctrl-C


class OneShotError(Exception):
    """A problem with the user's input or environment: one line, exit code 2."""

    exit_code = EXIT_USAGE


class UsageError(OneShotError, ValueError):
    """A command-line value that makes no sense (a negative count, an unknown name)."""


class OutputExistsError(OneShotError, FileExistsError):
    """An output the user made is in the way: nothing is overwritten without `--overwrite`."""


class ConfigFileError(OneShotError, ValueError):
    """A YAML/JSON file of the project's (recipe, object database, eval suite) that is missing or malformed."""
