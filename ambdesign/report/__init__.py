"""The review page of a run (``amb report``) and the comparison of two runs (``amb diff``),
rendered with Jinja2 from the artefacts' gates, metrics, headers and figures."""

from .run import Run, load_run  # noqa: F401
