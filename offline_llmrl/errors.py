"""The one error base class: bad input or a run that cannot go on, said in one line.

Every module's own error (``PromptError``, ``BackendError``, ``RunError``, ...) derives from
``OfflineLLMRLError``; the command line catches it once, prints its first line and exits 2.
"""

from __future__ import annotations


class OfflineLLMRLError(Exception):
    """A problem the user can fix; the message names the fix in its first line."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``), taken like Ctrl-C: a run saves its model and stops; a grid stops
    its workers."""
