"""The one error type for bad user input (configs, specs, files): its message names the problem."""


class ConfigError(ValueError):
    """A value the user gave is invalid. The message names the field, the expected and the found."""
