"""One exception type for every user-facing error: the CLI prints its message on one line."""


class TaskRLError(Exception):
    """An error caused by user input or run state, with a message that says what to do."""
