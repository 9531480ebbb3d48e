"""Errors that mean "the input is wrong": the CLI prints them as one line and
exits with code 2. Anything else is a bug and keeps its traceback."""


class QuadsmcError(Exception):
    """Base of every user-facing error."""


class ParameterError(QuadsmcError, ValueError):
    """A parameter broke its rule. ``str(err)`` is one line that names it."""

    def __init__(self, name: str, message: str):
        self.name = name
        super().__init__(f"{name}: {message}")


class UserError(QuadsmcError):
    """Bad input that is not a single parameter: a file, a path, an option."""


def disk_reason(exc: BaseException) -> str:
    """Why a write failed, in a few words: the errno's text (``No space left
    on device``) when the error or its cause carries one (pyarrow writes it
    into its message as ``[errno 28]``), else its first line."""
    import os
    import re
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        num = getattr(e, "errno", None)
        if isinstance(num, int) and num > 0:
            return os.strerror(num)
        m = re.search(r"\[errno (\d+)\]", str(e), re.I)
        if m:
            return os.strerror(int(m.group(1)))
        e = e.__cause__ or e.__context__
    text = " ".join(str(exc).split())
    return text[:160] or type(exc).__name__


def shown(value, width: int = 60) -> str:
    """``repr(value)`` for a message: cut to about ``width`` characters and
    a few levels deep (reprlib), so that neither a huge nor a deeply nested
    value makes the one line long or raises RecursionError."""
    import reprlib
    r = reprlib.Repr()
    r.maxlevel, r.maxstring, r.maxother, r.maxlist, r.maxdict = 3, width, width, 6, 4
    text = r.repr(value)
    return text if len(text) <= width + 10 else text[:width] + "..."


def check_keys(where: str, table, allowed, context: str = "") -> None:
    """Refuse a table with keys outside ``allowed``: one line naming them and
    the keys that are allowed (``context`` goes after the names)."""
    extra = set(table) - set(allowed)
    if extra:
        raise UserError(f"{where}: unknown key(s) {', '.join(sorted(extra))}{context} "
                        f"(allowed: {', '.join(sorted(allowed))})")
