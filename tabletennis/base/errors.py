"""The one exception type for bad input, which the command line reports as one line and exit 2."""


class UsageError(ValueError):
    """Bad input from a user: an unknown preset, a corrupted file, a non-positive count.

    Code that checks input raises it with a message that names the problem;
    ``tabletennis.cli.main`` prints ``error: <message>`` on stderr and exits with code 2. Any
    other exception is a bug and exits with code 1 and its traceback.
    """


class StdoutError(Exception):
    """Standard output cannot be written (closed, or its device full): exit 2 with one line.

    A broken pipe is not one of these: it raises ``BrokenPipeError``, which ends quietly.
    """


#: The logger of ``warn``; the command line prints its records as ``tabletennis: warning: ...``.
WARNINGS_LOGGER = "tabletennis.warnings"
_warned: set[str] = set()


def warn(message: str) -> None:
    """Tell the user, once per process, about something that works but not as they may expect.

    (A ball file whose balls fly away, a cache that cannot be written.) Goes to the
    ``tabletennis.warnings`` logger, which ``tabletennis.cli`` prints as one line on stderr.
    """
    import logging

    if message in _warned:
        return
    _warned.add(message)
    logging.getLogger(WARNINGS_LOGGER).warning(message)
