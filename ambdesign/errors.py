"""User-facing errors: the CLI turns each into a one-paragraph message and exit code 2, except
:class:`GateError` (a refused safety gate), which exits 1."""


class AmbError(Exception):
    """A user error (bad recipe, bad data, bad artefact) or a failed design gate."""


class RecipeError(AmbError):
    """The recipe file is missing, not YAML, or fails validation."""


class ArtefactError(AmbError):
    """An artefact is missing, corrupt, of the wrong schema, or stale."""


class DataError(AmbError):
    """Experiment or plant data has the wrong shape, rate, or non-finite values."""


class GateError(AmbError):
    """A design failed its safety gate; nothing was written (exit 1)."""


class NonFiniteError(ArtefactError):
    """A value about to be written is NaN or Inf; nothing was written."""
