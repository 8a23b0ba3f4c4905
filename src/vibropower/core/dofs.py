"""References to one DOF of a named substructure: ``"name.dof"`` or ``(name, dof)``.

A substructure's DOF labels are on :attr:`vibropower.Substructure.dofs`.  A reference
string splits at its *first* dot, so a DOF label may contain dots (a beam's ``"w@3.5"``)
but a substructure name used in an :class:`~vibropower.Assembly` may not.
"""

from __future__ import annotations

import unicodedata

from .errors import InputError

__all__ = ["DofRef", "parse_ref", "check_name", "format_ref"]

#: A reference as accepted by the API.
DofRef = str | tuple[str, str]


def check_name(name: object, what: str = "substructure name") -> str:
    """Validate a name usable in references: a non-empty string with no ``"."``.

    Parameters
    ----------
    name : object
        The name to check.
    what : str
        What it names, for the error message.

    Raises
    ------
    InputError
        Naming the offending value.
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise InputError(f"{what} {name!r} must be a non-empty string without outer blanks")
    if "." in name:
        raise InputError(
            f"{what} {name!r} contains '.', which separates name and DOF in a reference "
            "'name.dof': rename it"
        )
    check_printable(name, what)
    return name


def check_printable(text: str, what: str) -> None:
    """Refuse a name or label holding a control character (a newline, a tab, U+0000 ...).

    Names and labels become CSV headers, plot legends and one-line messages; a newline in
    one splits a header row in two for every program that reads lines.

    Parameters
    ----------
    text : str
        The name or label.
    what : str
        What it is, for the message.

    Raises
    ------
    InputError
        Naming the character.
    """
    bad = next((c for c in text if unicodedata.category(c).startswith("C")), None)
    if bad is not None:
        raise InputError(f"{what} {text!r} contains the control character U+{ord(bad):04X}: "
                         "names and labels are one line of printable text")


def parse_ref(ref: object) -> tuple[str, str]:
    """``"name.dof"`` or ``(name, dof)`` to ``(name, dof)``.

    Parameters
    ----------
    ref : str or (str, str)
        ``"name.dof"`` (split at the first ``"."``) or a pair.

    Examples
    --------
    >>> parse_ref("raft.w@3.5")
    ('raft', 'w@3.5')
    >>> parse_ref(("machine", "foot1"))
    ('machine', 'foot1')
    """
    if isinstance(ref, tuple):
        if len(ref) != 2 or not all(isinstance(x, str) and x for x in ref):
            raise InputError(f"DOF reference {ref!r} must be a (name, dof) pair of strings")
        return ref[0], ref[1]
    if not isinstance(ref, str):
        raise InputError(
            f"DOF reference {ref!r} must be a string 'name.dof' or a (name, dof) tuple"
        )
    name, dot, dof = ref.partition(".")
    if not dot or not name or not dof:
        raise InputError(
            f"DOF reference {ref!r} is not of the form 'name.dof' (a substructure name, "
            "a dot, one of its DOF labels)"
        )
    return name, dof


def format_ref(name: str, dof: str) -> str:
    """``(name, dof)`` as the string ``"name.dof"``.

    Parameters
    ----------
    name : str
        Substructure (part) name.
    dof : str
        DOF label of that part.
    """
    return f"{name}.{dof}"
