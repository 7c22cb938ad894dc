"""Errors of the vision pipeline: each names the image or source, so one line tells the operator what to fix."""

from __future__ import annotations

from core.errors import UserError


class ImageError(UserError):
    """An image that cannot be used: missing, empty, truncated, corrupt, too small."""


class SourceError(UserError):
    """A camera, stream, URL or folder that cannot deliver a frame (unreachable, stopped answering, exhausted)."""


class SourceTimeout(SourceError):
    """A source that did not deliver a frame within its timeout."""


class EndOfSource(SourceError):
    """A folder source that has delivered all of its images."""


class RoiError(UserError):
    """A region of interest that cannot be parsed, or a tray that cannot be found in the image."""


class MethodUnavailable(UserError):
    """A classification method whose model is not built or not trained yet."""
