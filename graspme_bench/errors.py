"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class GraspmeError(Exception):
    """A problem with the user's input (a file, a definition, an option), stated in one line."""


class DefinitionError(GraspmeError):
    """An object definition or split spec that cannot be used: names the file and the field."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field = source, field
        super().__init__(f"{source}: {field}: {message}")
