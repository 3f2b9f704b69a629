"""The one exception type for bad input.

Every stage raises :class:`InputError` for data it cannot use; the CLI turns it into one
``error: …`` line on stderr and exit code 2. The message says what is wrong and where
(file, frame, line), so it stands on its own. Input a stage can use, but not quite as asked,
gets an :class:`InputWarning` (``warnings.warn``), which the CLI prints as one ``warning: …`` line.
"""


class InputError(ValueError):
    """Bad input: a file, a frame, an argument. The message is shown to the user as is."""


class InputWarning(UserWarning):
    """Input a stage could use only in part as asked (the message says how); shown to the user as is."""
