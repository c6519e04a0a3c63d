"""The library's errors for bad input: all GraspmeError, which the CLI turns into one line and
exit status 2 (cli.py's one boundary). A Python caller catches GraspmeError, or a subclass."""


class GraspmeError(Exception):
    """A problem with the user's input (a file, a definition, an option), stated in one line."""


class DefinitionError(GraspmeError):
    """An object definition or split spec that cannot be used: names the file and the field."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field = source, field
        super().__init__(f"{source}: {field}: {message}")


class OptionError(GraspmeError):
    """An option (of a function, or a plugin's declared option) with a value it does not take."""


class MissingDependency(GraspmeError, ImportError):
    """An optional dependency that the asked-for work needs is not installed; says what to install."""

    def __init__(self, what: str, extra: str | None = None, install: str | None = None):
        how = install or (f"pip install 'graspme-bench[{extra}]'" if extra else None)
        super().__init__(f"{what} is not installed{f': {how}' if how else ''}")
