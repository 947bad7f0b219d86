"""The one error a scenario gives: a single line naming the field and the fix."""


class ScenarioError(ValueError):
    """A scenario file or one of its fields is invalid; the message names it."""


class ScenarioErrors(ScenarioError):
    """Every problem found in one pass over a file, each its own line (``problems``), so that an
    author fixes them all at once instead of one per run."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


def problems_of(e: ScenarioError) -> list[str]:
    """The lines of `e`: its problems, or the one it is."""
    return list(e.problems) if isinstance(e, ScenarioErrors) else [str(e)]
