"""Errors that granwarp raises for bad input, for outputs it cannot write and for rows it cannot solve."""

from __future__ import annotations


class GranwarpError(Exception):
    """Base class: the CLI prints these as one line and exits with status 2."""


class SceneError(GranwarpError, ValueError):
    """A scene (file, dict or override) is invalid; `problems` lists one message per problem."""

    SHOWN = 20  # problems the message lists (a file of thousands of bad keys: the first, and how many more)

    def __init__(self, problems: list[str], source: str = "scene"):
        self.problems = list(problems)
        self.source = source
        more = len(self.problems) - self.SHOWN
        # one line: a key of the file may hold a line break (a quoted TOML key)
        shown = [f"{source}: {p}".replace("\n", "\\n") for p in self.problems[: self.SHOWN]]
        super().__init__("; ".join(shown + ([f"and {more} more problems"] if more > 0 else [])))

    def __reduce__(self):  # pickled whole (a Ray task's error reaches the driver so)
        return type(self), (self.problems, self.source)


class OutputError(GranwarpError):
    """An output that cannot be written, or that is not this run's to replace: one line naming it."""


class SolverError(GranwarpError, RuntimeError):
    """A row that could not be solved: names the pile and the row."""

    def __init__(self, pile: int, row: int, reason: str):
        self.pile = pile
        self.row = row
        self.reason = reason
        super().__init__(f"pile {pile}, row {row}: {reason}")

    def __reduce__(self):
        return type(self), (self.pile, self.row, self.reason)
