"""The one exception type for bad input, raised at the borders (files, command line)."""


class InputError(ValueError):
    """Bad user input: the message names the file, key, row or flag that is wrong.

    The command line turns it into one line on stderr and exit status 2.
    """
