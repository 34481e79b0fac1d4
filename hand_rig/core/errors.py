"""The one exception type of hand_rig."""


class HandRigError(ValueError):
    """Bad input to hand_rig, with the field, file or DOF it concerns.

    Parameters
    ----------
    message : str
        What was expected and what came.
    where : str, optional
        The offending field, file, DOF or bone; prefixed to the message.

    Examples
    --------
    >>> str(HandRigError("unknown DOF 'index.mcp.twist'", where="dofs[3].name"))
    "dofs[3].name: unknown DOF 'index.mcp.twist'"
    """

    def __init__(self, message, where=None):
        self.where = where
        self.detail = message
        super().__init__(f"{where}: {message}" if where else message)
