"""Exceptions raised by bwuq. The CLI turns each into one line and exit code 2."""


class BwuqError(Exception):
    """Base class of every error bwuq raises on purpose."""


class RecordError(BwuqError, ValueError):
    """A manifest or record file is unusable; ``str()`` names the file and the problem."""

    def __init__(self, path, problem):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ModelError(BwuqError, ValueError):
    """Parameters or settings that do not define a valid Bouc-Wen model or identification."""


class RecordWarning(UserWarning):
    """A record that is usable only in part, or not at all (left out): the CLI prints it."""
