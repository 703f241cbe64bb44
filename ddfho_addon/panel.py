"""(placeholder, being written)"""


def register() -> None:
    pass


def unregister() -> None:
    pass
