"""Looking the paper's numbers up by domain and method label (the numbers: :mod:`vpa.paper`,
held by the domain profiles, :mod:`vpa.domains`)."""

from __future__ import annotations

from typing import Any

from vpa.paper import (
    ROPE_MOVING_PLAUSIBLE,
    ROPE_MOVING_SUCCESS_OF_PLAUSIBLE,
    TABLE_I,
    TABLE_II,
    PaperRow,
)

__all__ = ["ROPE_MOVING_PLAUSIBLE", "ROPE_MOVING_SUCCESS_OF_PLAUSIBLE", "TABLE_I", "TABLE_II",
           "PaperRow", "paper_row", "table", "table_name"]


def table(domain: str) -> tuple[PaperRow, ...]:
    """The paper's table for ``domain`` (its profile's ``paper_table``; empty: none)."""
    from vpa import domains

    p = domains.find(domain)
    return p.paper_table if p is not None else ()


def table_name(domain: str) -> str | None:
    """The name of the paper's table for ``domain`` ("Table I"), or None."""
    from vpa import domains

    p = domains.find(domain)
    return (p.paper_table_name or None) if p is not None else None


def paper_row(domain: str, label: str) -> PaperRow | None:
    """The paper's row for our method ``label`` in ``domain``, or None."""
    return next((row for row in table(domain) if row.label == label), None)


def __getattr__(name: str) -> Any:
    # TABLES and TABLE_NAMES, keyed by domain, read from the domain profiles on first use.
    from vpa import domains

    if name == "TABLES":
        return {n: p.paper_table for n, p in domains.PROFILES.items() if p.paper_table}
    if name == "TABLE_NAMES":
        return {n: p.paper_table_name for n, p in domains.PROFILES.items()
                if p.paper_table_name}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
