"""Exceptions that the CLI turns into clear messages and non-zero exit codes.

Every user-facing failure derives from :class:`GranflowError`; the CLI prints ``str(err)`` and
exits with ``err.exit_code``. Internal bugs are not wrapped, so they still show a traceback.

The exit codes, one table for every command (the README repeats it):

====  =====================================================================================
code  meaning
====  =====================================================================================
0     success
1     any other failure the user can act on (:class:`GranflowError`)
2     bad input: a config key, an input file, an output path, an unknown plugin
3     a fit that did not converge or cannot be trusted (:class:`FitError`)
4     a numerical failure detected early (:class:`NumericalError`: divergent series,
      an unresolved contact, a run that blew up)
130   interrupted by SIGINT (Ctrl-C); a run leaves a valid, resumable file
143   interrupted by SIGTERM; likewise
====  =====================================================================================
"""


class GranflowError(Exception):
    """A failure the user can act on. ``exit_code`` is what the CLI returns.

    It crosses process boundaries whole (a figure worker, a sweep's Dask workers): pickled,
    it comes back as the same class with the same message and attributes, though a subclass's
    ``__init__`` takes other arguments than the message (``Exception`` would call it again
    with the message alone, and fail or lose the attributes)."""

    exit_code = 1

    def __reduce__(self):
        return _rebuilt, (type(self), self.args, self.__dict__)


def _rebuilt(cls: type[GranflowError], args: tuple, state: dict) -> GranflowError:
    """A pickled error as it was raised, without calling its ``__init__`` again."""
    err = cls.__new__(cls)
    err.args = args
    err.__dict__.update(state)
    return err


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


class OutputPathError(GranflowError):
    """An output path that cannot be written (checked before any work starts)."""

    exit_code = 2

    def __init__(self, path, message: str):
        self.path = str(path)
        super().__init__(f"{path}: {message}")


class NumericalError(GranflowError):
    """A numerical problem detected early (divergent series, ill-posed fit, unresolved contact)."""

    exit_code = 4


class FitError(NumericalError):
    """A fit that did not converge, or whose result cannot be trusted (too few data, no error
    bars, a runaway parameter). Bad input to a fit (a missing field, a file with fewer layers
    than parameters) is a :class:`ConfigError` / :class:`InputFileError` instead, exit 2."""

    exit_code = 3


class InputWarning(UserWarning):
    """Input that is read, but not as written: says what was taken how, naming file and line."""


#: exit status of a run stopped by a signal: 128 + the signal number, as shells report it
EXIT_SIGINT = 130
EXIT_SIGTERM = 143
