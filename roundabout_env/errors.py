"""Errors a user can cause with their input. The command line turns them into one line on stderr."""


class DataError(ValueError):
    """Bad or missing input data: names the file (and row) and what is wrong."""

    def __init__(self, path, message: str, row: int | None = None):
        self.path = str(path)
        self.row = row
        where = f"{self.path}, row {row}" if row is not None else self.path
        super().__init__(f"{where}: {message}")


class DataWarning(UserWarning):
    """Input that is skipped, not refused (e.g. tracks of a single frame); the message says what and how many."""
