"""The errors every raw-layout reader raises: a file that is missing or malformed, a frame that cannot be
decoded. Their own module so that any reader may import them without importing another reader."""

from __future__ import annotations

__all__ = ["FolderFormatError", "UnreadableFrameError"]


class FolderFormatError(ValueError):
    """A file of a folder/video recording is missing or malformed; the message names the file (and line)."""


class UnreadableFrameError(FolderFormatError):
    """An image file is truncated or cannot be decoded (``on_error=skip`` drops its frame)."""
