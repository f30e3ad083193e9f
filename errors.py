"""The project's one exception root and its families.

Every error a user can cause (a bad file, a bad request) is raised as a subclass of
:class:`PipelineError`, whose message names the thing that was wrong and says what to do.
``pipeline.py`` prints these as one clean line and exits with status 2; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations


class PipelineError(Exception):
    """Root of every error the pipeline raises on purpose."""


class URDFError(PipelineError):
    """A URDF that cannot be used: missing, bad XML, no actuated joint, unresolved mesh."""


class FrameNotFound(URDFError):
    """A frame name that the model does not have; the message lists those it has."""


class ConfigError(PipelineError):
    """A parameter file or a request (flag values, design request) that is not valid."""


class LogError(PipelineError):
    """A joint log that cannot be read or is not valid (missing column, NaN, time order)."""


class OutputExistsError(PipelineError):
    """An output path that already exists and would be overwritten."""
