"""The exception types: bad input, raised at the borders (files, command line, library calls), and a numerical
solver that found no answer."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: the message names the file, key, row or parameter that is wrong.

    The library names its own parameters (``T``, ``theta_f``, ``torque_max``): a message about one starts with
    the parameter's name and carries it in `param`. The command line turns the error into one line on stderr and
    exit status 2, with the parameter's name replaced by the flag that set it (``T`` -> ``--time``).
    """

    def __init__(self, message: str, *, param: str | None = None):
        super().__init__(message)
        self.param = param


def param_error(param: str, problem: str) -> InputError:
    """InputError about library parameter `param`: the message is "<param> <problem>"."""
    return InputError(f"{param} {problem}", param=param)


class SolverError(RuntimeError):
    """A numerical solver stopped without an answer for a reason other than bad input (an LP's time limit or
    numerical trouble, a fit that did not converge): the command line says it in one line, exit status 1."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status
