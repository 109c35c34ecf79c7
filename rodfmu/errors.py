"""The errors for bad input: :class:`ParameterError` (every layer that checks input) and
:class:`CliError` (the command line's one-line error, raised by every subcommand module).

(How a run stops — SolverError, BudgetError, Interrupted — is in :mod:`rodfmu.budget`;
a refused state file is :class:`rodfmu.snapshot_io.StateError`.)

A :class:`ParameterError` carries what a host needs to react without reading the
message: the field (dotted, as in a TOML scene: ``"numerics.dt"``), the value
given, the allowed range or choices and the unit. The schema (``rodfmu schema``),
the CLI and the FMU slave read these attributes; the message is for people.
It is a ``ValueError``, so code that catches ``ValueError`` keeps working.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence


class ParameterError(ValueError):
    """An input outside what the solver accepts.

    Attributes
    ----------
    field : str
        Dotted name of the input (``"loads.F"``, ``"numerics.N"``, ``"slack"``).
    value : Any
        The value that was given.
    allowed : str
        The field's whole rule in words, whatever the value broke (``"[0.0001, 0.7]"``,
        ``"> 0"``, ``"integer in [4, 100000]"``, ``"one of 'FF', 'PF', 'CF'"``,
        ``"true or false"``): ``rodfmu schema`` prints it as the allowed range.
    unit : str
        SI unit of the field (``"1"`` for dimensionless, ``""`` for none).
    low, high : float or None
        Bounds, when the rule is a range (inclusive unless the text says otherwise).
    choices : tuple or None
        The options, when the rule is a choice.
    """

    def __init__(self, field: str, value: Any, allowed: str, unit: str = "",
                 message: Optional[str] = None, low: Optional[float] = None,
                 high: Optional[float] = None, choices: Optional[Sequence[Any]] = None):
        self.field = field
        self.value = value
        self.allowed = allowed
        self.unit = unit
        self.low = low
        self.high = high
        self.choices = tuple(choices) if choices is not None else None
        if message is None:
            unit_text = f" [{unit}]" if unit else ""
            message = f"{field} must be {allowed}{unit_text}, got {value!r}"
        super().__init__(message)


class CliError(Exception):
    """Bad command-line input: ``rodfmu`` shows it as one line ``rodfmu: error: <message>``
    and exits with status 2. Raised by :mod:`rodfmu.cli` and the subcommand modules
    (:mod:`rodfmu.orbits.commands`, :mod:`rodfmu.viz.commands`), which import it from here so
    that none of them imports the CLI."""
