"""The sweep's one-line errors (each a ValueError; the CLI prints the message, not a traceback)."""


class SweepError(ValueError):
    """A sweep cannot go on; the message names what and why."""


class SpecError(SweepError):
    """A sweep spec (or one of its points) breaks a rule; the message names the field and the rule."""


class ResultsError(SweepError):
    """A results directory cannot be read or plotted as asked; the message names the option and the rule."""


class BackendError(SweepError):
    """The backend lost work (a worker died, the scheduler went away); finished points are kept."""
