"""The one exception type for bad input, which the command line reports as one line and exit 2."""


class UsageError(ValueError):
    """Bad input from a user: an unknown preset, a corrupted file, a non-positive count.

    Code that checks input raises it with a message that names the problem;
    ``tabletennis.cli.main`` prints ``error: <message>`` on stderr and exits with code 2. Any
    other exception is a bug and exits with code 1 and its traceback.
    """
