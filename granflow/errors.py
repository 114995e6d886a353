"""Exceptions that the CLI turns into clear messages and non-zero exit codes.

Every user-facing failure derives from :class:`GranflowError`; the CLI prints ``str(err)`` and
exits with ``err.exit_code``. Internal bugs are not wrapped, so they still show a traceback.
"""


class GranflowError(Exception):
    """A failure the user can act on. ``exit_code`` is what the CLI returns."""

    exit_code = 1


class ConfigError(GranflowError):
    """A bad configuration: names the file, the key path, the bad value and what is allowed."""

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        where = ": ".join(p for p in (source, key) if p)
        super().__init__(f"{where}: {message}" if where else message)


class InputFileError(GranflowError):
    """An input file that cannot be read: names the file (and line where known)."""

    exit_code = 2

    def __init__(self, path, message: str, *, line: int | None = None):
        self.path = str(path)
        self.line = line
        loc = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{loc}: {message}")


class SchemaVersionError(InputFileError):
    """A profile or trajectory file written with an unknown major schema version."""


class PluginNotFoundError(GranflowError):
    """A plugin name that no installed package provides; the message lists what is installed."""

    exit_code = 2


class NumericalError(GranflowError):
    """A numerical problem detected early (divergent series, ill-posed fit, unresolved contact)."""

    exit_code = 4
