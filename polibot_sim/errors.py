"""Errors the user can act on.  The CLI prints their message on one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user: a value, a file or a name. The message says what was expected."""


class ConfigError(UserError):
    """A malformed or out-of-range robot config value."""


class TerrainError(UserError):
    """A terrain that cannot be built from the given parameters."""


class ScenarioError(UserError):
    """An unknown scenario or a bad scenario option."""
