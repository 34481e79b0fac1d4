"""Argument helpers shared by the CLI commands."""

from __future__ import annotations

import math

from ..core.errors import HandRigError


def parse_assignments(items, option, dof_names):
    """Parse ``DOF=VALUE`` strings into a dict, with one-line errors.

    Parameters
    ----------
    items : list of str or None
        The raw arguments.
    option : str
        Option name for messages, e.g. ``"--pin"``.
    dof_names : sequence of str
        Valid DOF names.

    Returns
    -------
    dict
        DOF name -> float.
    """
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise HandRigError(f"expected DOF=VALUE; got {item!r}", where=option)
        if name not in dof_names:
            raise HandRigError(f"unknown DOF {name!r}", where=option)
        if name in out:
            raise HandRigError(f"DOF {name!r} given twice", where=option)
        try:
            number = float(value)
        except ValueError:
            raise HandRigError(f"expected a number for {name}; got {value!r}",
                               where=option) from None
        if not math.isfinite(number):
            raise HandRigError(f"expected a finite number for {name}; got {value!r}",
                               where=option)
        out[name] = number
    return out
