"""Project exceptions; each subclasses a built-in so callers may catch either."""


class EVShieldError(Exception):
    """Base class of every EV-Shield error."""


class DimensionError(EVShieldError, ValueError):
    """An array has the wrong shape."""


class CaseError(EVShieldError, ValueError):
    """The grid case is invalid or inconsistent."""


class SynthesisError(EVShieldError, RuntimeError):
    """An LMI synthesis failed, was infeasible, or did not pass verification."""


class GainFileError(EVShieldError, ValueError):
    """A gain file is missing, corrupted, or does not match the case in use."""
