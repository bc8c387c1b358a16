"""The project's one root exception and its families."""


class GimbalError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(GimbalError, ValueError):
    """A scenario, parameter set or command-line configuration is invalid; names the key."""


class CodecError(GimbalError):
    """A physical sample cannot become a frame (non-finite value, unknown field)."""


class BusError(GimbalError):
    """The CAN bus could not be opened or was lost."""


class OutputError(GimbalError):
    """An output the command was asked for (a figure) could not be written: the disk
    refused it (full, over a size limit, an I/O error); names the file."""

