"""Counterbalanced order of the admittance terms: a balanced Latin square (Williams design).

For an even number ``n`` of conditions, row 0 is ``0, 1, n-1, 2, n-2, 3, ...``
and row ``r`` adds ``r`` to every entry (mod ``n``). Across the ``n`` rows every
condition appears once in every row and once in every position, and every
ordered pair ``(a, b)`` of different conditions follows each other exactly once
(first-order carry-over balanced). With 8 terms, 8 subjects complete the design.

A subject's row comes from the subject ID: the integer at the end of the ID
(``S03`` -> 3, row ``(3 - 1) mod 8``); an ID without digits is hashed (SHA-256),
so the same ID always gets the same row on any machine.
"""

from __future__ import annotations

import hashlib
import re

__all__ = ["balanced_latin_square", "subject_row", "term_order"]


def balanced_latin_square(n: int) -> list[list[int]]:
    """The ``n x n`` balanced Latin square of conditions ``0..n-1`` (``n`` even).

    Parameters
    ----------
    n : int
        Number of conditions, even and >= 2 (for odd ``n`` no single square is carry-over balanced).

    Returns
    -------
    list of list of int
        Row ``r`` is the order of the ``r``-th subject.
    """
    if not isinstance(n, int) or n < 2 or n % 2:
        raise ValueError(f"balanced_latin_square: n must be an even integer >= 2, got {n!r}")
    first = [0]
    lo, hi = 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    return [[(c + r) % n for c in first] for r in range(n)]


def subject_row(subject: str, n: int) -> int:
    """Row of the balanced Latin square for ``subject`` (see the module docstring).

    Parameters
    ----------
    subject : str
        The subject ID (surrounding blanks ignored): the integer it ends with
        gives the row (``S03`` -> ``(3 - 1) mod n``); an ID without a final
        integer is hashed (SHA-256).
    n : int
        Number of rows of the square (the number of terms).

    Returns
    -------
    int
        The row, in ``0 .. n-1``.

    Raises
    ------
    ValueError
        The subject ID is empty.
    """
    subject = str(subject).strip()
    if not subject:
        raise ValueError("subject ID is empty")
    m = re.search(r"(\d+)$", subject)
    if m:
        return (int(m.group(1)) - 1) % n
    return int(hashlib.sha256(subject.encode()).hexdigest(), 16) % n


def term_order(subject: str, n_terms: int = 8) -> tuple[int, list[int]]:
    """``(row, order)`` for a subject: the experiments (1-based, Table III numbering) in the order to run them.

    Parameters
    ----------
    subject : str
        The subject ID (see :func:`subject_row`).
    n_terms : int
        Number of admittance terms, even (8: Table III).

    Returns
    -------
    row : int
        The subject's row of the balanced Latin square, in ``0 .. n_terms-1``.
    order : list of int
        The experiments ``1 .. n_terms`` in the order to run them.

    Raises
    ------
    ValueError
        The subject ID is empty, or ``n_terms`` is not an even integer >= 2.
    """
    row = subject_row(subject, n_terms)
    return row, [c + 1 for c in balanced_latin_square(n_terms)[row]]
