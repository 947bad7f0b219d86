"""The one error a scenario gives: a single line naming the field and the fix."""


class ScenarioError(ValueError):
    """A scenario file or one of its fields is invalid; the message names it."""
