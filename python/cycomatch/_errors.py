"""The exceptions cycomatch raises. Their messages are the command line's (file, line, key)."""


class CycomatchError(Exception):
    """Any error of the cycomatch library (a failed stage, the cache, ...)."""


class MissingFileError(CycomatchError, FileNotFoundError):
    """A mesh, ground-truth, map or pipeline file that does not exist."""


class FormatError(CycomatchError, ValueError):
    """A file that cannot be read: the message names the file and the line (or byte)."""


class MeshError(CycomatchError, ValueError):
    """A mesh that is not valid (no faces, an index out of range, ...)."""


class ConfigError(CycomatchError, ValueError):
    """A bad pipeline file or override: the message names the file, the line and the key,
    and the allowed values."""


__all__ = ["CycomatchError", "MissingFileError", "FormatError", "MeshError", "ConfigError"]
