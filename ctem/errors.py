"""The one exception type that the command line turns into a clear one-line message and exit code 1."""


class CtemError(Exception):
    """A user-facing error. The message names the file, frame and field at fault."""
