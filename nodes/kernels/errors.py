"""The one exception kernels raise for input they cannot use.

Kernels raise :class:`InvalidInput` with a message that says what is wrong
(which mesh, which index, which value). The engine reports it as bad input
(exit code 2, no traceback) under the id of the node that ran the kernel; any
other exception is treated as a bug.
"""



class InvalidInput(ValueError):
    """Input data that no algorithm step can use: say what is wrong and where."""

    # Read by the engine (animsynth.graph.errors.is_input_error): reported as bad input.
    bad_input = True
