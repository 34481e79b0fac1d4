"""``blender -b --command hand_rig <cmd> ...``: the CLI as a registered Blender command.

With the extension installed and enabled, every ``python -m hand_rig`` command is
also reachable from the Blender binary, e.g.::

    blender -b --command hand_rig render seq.json --out out/
    blender -b --command hand_rig dataset --count 1000 --seed 1 --out ds/ --shard 3/10

The callback hands its arguments to :func:`hand_rig.cli.main` (same parser, same
one-line errors and exit codes).
"""

from __future__ import annotations

import bpy

CLASSES = ()

#: Command id given to ``--command``.
COMMAND_ID = "hand_rig"
_HANDLE = []


def execute(argv):
    """Run the hand_rig CLI with ``argv`` (the arguments after the command id).

    Parameters
    ----------
    argv : list of str

    Returns
    -------
    int
        Exit status (0 success, 2 bad input).
    """
    from ..cli import main

    try:
        return int(main(list(argv)) or 0)
    except SystemExit as exc:  # argparse --help / usage errors
        return exc.code if isinstance(exc.code, int) else 1


def register_extra():
    """Register the ``hand_rig`` command (Blender 4.2+)."""
    if not _HANDLE and hasattr(bpy.utils, "register_cli_command"):
        _HANDLE.append(bpy.utils.register_cli_command(COMMAND_ID, execute))


def unregister_extra():
    """Unregister the command."""
    while _HANDLE:
        bpy.utils.unregister_cli_command(_HANDLE.pop())
